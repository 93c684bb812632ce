"""The native ops (radet.modules.native, csrc/sparse_ops.cpp) against brute-force loops and against the torch
forms: the pairs convolution, the rule books; the selection of the form; the fallback when the build fails.

The layer-level oracles (F.conv2d for SubMConv2d / SparseConv2d, brute-force KPConv) run through both
forms as well: test_sparse.py's ``conv_path`` fixture has a "pairs-torch" case beside "pairs", and the
KPConv layers here are checked native against torch.
"""

from __future__ import annotations

import warnings

import pytest
import torch
from torch import nn

from radet.modules import native
from radet.modules.kpconv import SparseKPConv
from radet.modules.rulebook import (
    RuleBook,
    disc_offset_list,
    kernel_offset_list,
    offset_rulebook,
    submanifold_rulebook,
)
from radet.modules.sparse_conv import rulebook_conv
from radet.modules.sparse_grid import BEVGrid, SparseGrid
from radet.modules.sparse_ops import voxel_padding

F64 = torch.float64

needs_native = pytest.mark.skipif(not native.available(), reason="the native ops did not build here")


def brute_force(features, weight, rulebook: RuleBook, bias=None) -> torch.Tensor:
    """out[o] = bias + sum over the pairs (i, o, k) of f[i] @ W_k, one pair at a time."""
    out = torch.zeros(rulebook.num_outputs, weight.shape[2], dtype=features.dtype)
    if bias is not None:
        out = out + bias
    ks = torch.repeat_interleave(torch.arange(len(rulebook.counts)), torch.tensor(rulebook.counts))
    rows = []
    for i, o, k in zip(rulebook.in_index.tolist(), rulebook.out_index.tolist(), ks.tolist(), strict=True):
        rows.append((o, features[i] @ weight[k]))
    for o, row in rows:
        out = out.index_add(0, torch.tensor([o]), row[None])
    return out


def hand_rulebook(gen: torch.Generator, m_in: int, m_out: int, counts: list[int], centre=None) -> RuleBook:
    """Random pairs, ``counts[k]`` for offset k; outputs may repeat within an offset (a rule book not
    made from offsets), the identity offset (if any) is (m, m) for every site."""
    ins, outs = [], []
    for k, n in enumerate(counts):
        if k == centre:
            ins.append(torch.arange(m_in))
            outs.append(torch.arange(m_out))
        else:
            ins.append(torch.randint(0, m_in, (n,), generator=gen))
            outs.append(torch.randint(0, m_out, (n,), generator=gen))
    return RuleBook(torch.cat(ins), torch.cat(outs), tuple(counts), m_in, m_out, centre)


def run_both(features, weight, rulebook, bias, probe):
    """(output, grad features, grad weight, grad bias) of rulebook_conv's pairs path, native then torch."""
    results = []
    for form in (True, False):
        with native.use_native(form):
            f = features.detach().clone().requires_grad_(features.requires_grad)
            w = weight.clone().requires_grad_()
            b = None if bias is None else bias.clone().requires_grad_()
            out = rulebook_conv(f, w, rulebook, b, algorithm="pairs")
            (out * probe).sum().backward()
            results.append((out.detach(), f.grad, w.grad, None if b is None else b.grad))
    return results


@needs_native
@pytest.mark.parametrize(
    ("counts", "centre", "with_bias", "features_grad"),
    [
        ([5, 0, 7, 9], 1, True, True),  # an identity offset with M_in == M_out, an empty offset
        ([0, 4, 0, 3, 8], None, False, True),  # no identity offset (a strided or into= rule book)
        ([6, 2, 0], None, True, False),  # the weight's gradient only (the first layer's input)
        ([0, 0], None, True, True),  # no pairs at all: bias only
    ],
)
def test_native_pairs_conv_equals_a_loop_over_the_pairs(counts, centre, with_bias, features_grad) -> None:
    gen = torch.Generator().manual_seed(len(counts) + 7 * (centre or 0))
    m = 6
    m_out = m if centre is not None else 5
    counts = [m if k == centre else n for k, n in enumerate(counts)]
    rulebook = hand_rulebook(gen, m, m_out, counts, centre)
    features = torch.randn(m, 3, generator=gen, dtype=F64).requires_grad_(features_grad)
    weight = torch.randn(len(counts), 3, 4, generator=gen, dtype=F64)
    bias = torch.randn(4, generator=gen, dtype=F64) if with_bias else None
    probe = torch.randn(m_out, 4, generator=gen, dtype=F64)
    native_result, torch_result = run_both(features, weight, rulebook, bias, probe)

    # oracle: the loop, differentiated by autograd
    f = features.detach().clone().requires_grad_()
    w = weight.clone().requires_grad_()
    b = None if bias is None else bias.clone().requires_grad_()
    expected = brute_force(f, w, rulebook, b)
    (expected * probe).sum().backward()
    grad_f, grad_w = (torch.zeros_like(x) if x.grad is None else x.grad for x in (f, w))  # None: no pairs
    oracle = (expected.detach(), grad_f if features_grad else None, grad_w, None if b is None else b.grad)
    for got in (native_result, torch_result):
        for value, want in zip(got, oracle, strict=True):
            if want is None:
                assert value is None
            else:
                torch.testing.assert_close(value, want, rtol=1e-12, atol=1e-12)


@needs_native
def test_native_pairs_conv_float32_close_to_float64() -> None:
    gen = torch.Generator().manual_seed(3)
    rulebook = hand_rulebook(gen, 40, 40, [40, 30, 25], centre=0)
    features = torch.randn(40, 16, generator=gen, dtype=F64)
    weight = torch.randn(3, 16, 8, generator=gen, dtype=F64)
    with native.use_native(True):
        out32 = rulebook_conv(features.float(), weight.float(), rulebook, algorithm="pairs")
    assert out32.dtype == torch.float32
    torch.testing.assert_close(out32.double(), brute_force(features, weight, rulebook), rtol=1e-5, atol=1e-5)


def random_grid(seed: int, shape=(20, 18), density=0.2, channels=3, batch_size=2) -> SparseGrid:
    gen = torch.Generator().manual_seed(seed)
    occ = torch.rand(batch_size, *shape, generator=gen) < density
    coords = occ.nonzero()
    feats = torch.randn(coords.shape[0], channels, generator=gen, dtype=F64)
    return SparseGrid.from_coords(feats, coords, shape, 1, batch_size)


@needs_native
@pytest.mark.parametrize("max_neighbors", [None, 5])
def test_kpconv_native_equals_torch_form_with_into_and_caps(max_neighbors) -> None:
    """A many-offset disc KPConv read from the sites before voxel padding into the padded ones (``into=``),
    with and without a cap: the native and torch forms give the same output and gradients."""
    geometry = BEVGrid(x_min=-5.0, x_max=5.0, y_min=-4.5, y_max=4.5, cell_size=0.5)
    grid = random_grid(seed=11, shape=geometry.shape())
    padded = voxel_padding(grid)
    conv = SparseKPConv(3, 4, radius=1.8, max_neighbors=max_neighbors).double()
    probe = torch.randn(padded.num_sites, 4, generator=torch.Generator().manual_seed(1), dtype=F64)
    results = []
    for form in (True, False):
        with native.use_native(form):
            conv.zero_grad()
            feats = grid.features.clone().requires_grad_()
            out = conv(grid.replace_features(feats), geometry, into=padded).features
            (out * probe).sum().backward()
            results.append((out.detach(), feats.grad, *(p.grad.clone() for p in conv.parameters())))
    for a, b in zip(*results, strict=True):
        torch.testing.assert_close(a, b, rtol=1e-12, atol=1e-12)
    assert len(disc_offset_list(1.8, 0.5)) > 9  # a many-offset kernel, not a 3 x 3


@needs_native
def test_native_offset_rulebook_matches_the_loop_on_a_grid() -> None:
    grid = random_grid(seed=5, channels=2)
    offsets = disc_offset_list(2.0, 1.0)
    rulebook = offset_rulebook(grid.coords, grid.coords, grid.spatial_shape, offsets, identity=True)
    weight = torch.randn(len(offsets), 2, 3, generator=torch.Generator().manual_seed(2), dtype=F64)
    with native.use_native(True):
        out = rulebook_conv(grid.features, weight, rulebook, algorithm="pairs")
    torch.testing.assert_close(out, brute_force(grid.features, weight, rulebook), rtol=1e-12, atol=1e-12)


class _Probe(nn.Module):
    """Records, at each call, whether the native form is selected."""

    def __init__(self) -> None:
        super().__init__()
        self.seen: list[bool] = []

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        self.seen.append(native.enabled())
        return x


@needs_native
def test_selection_by_context_environment_and_pinned_module(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("RADET_NATIVE", "0")
    assert not native.enabled()
    monkeypatch.setenv("RADET_NATIVE", "1")
    assert native.enabled()
    with native.use_native(False):
        assert not native.enabled()
    monkeypatch.setenv("RADET_NATIVE", "maybe")
    with pytest.raises(ValueError, match="RADET_NATIVE='maybe'"):
        native.enabled()
    monkeypatch.setenv("RADET_NATIVE", "1")

    outer = nn.Sequential(_Probe())
    handles = native.pin_form(outer, False)
    outer(torch.zeros(1))
    outer[0](torch.zeros(1))  # a direct call of a child, as radet.bench's stage timing makes
    assert outer[0].seen == [False, False] and native.enabled()  # restored after each call
    for handle in handles:
        handle.remove()
    outer(torch.zeros(1))
    assert outer[0].seen[-1] is True


def test_a_failed_build_warns_once_and_the_torch_form_runs(monkeypatch: pytest.MonkeyPatch) -> None:
    builds = []

    def fail(verbose: bool = False) -> None:
        builds.append(verbose)
        raise RuntimeError("Error building extension 'radet_native'\nc++: not found")

    monkeypatch.setattr(native, "_state", {"loaded": None, "enabled": None})
    monkeypatch.setattr(native, "build", fail)
    monkeypatch.setenv("RADET_NATIVE", "1")
    with pytest.warns(
        RuntimeWarning, match="native ops unavailable .*Error building extension 'radet_native'"
    ):
        assert not native.enabled()
    with warnings.catch_warnings(record=True) as later:
        warnings.simplefilter("always")
        assert not native.enabled()
    assert later == [] and len(builds) == 1  # no second warning, no second build
    gen = torch.Generator().manual_seed(0)
    rulebook = hand_rulebook(gen, 4, 4, [4, 3], centre=0)
    features, weight = (
        torch.randn(4, 2, generator=gen, dtype=F64),
        torch.randn(2, 2, 3, generator=gen, dtype=F64),
    )
    out = rulebook_conv(features, weight, rulebook, algorithm="pairs")
    torch.testing.assert_close(out, brute_force(features, weight, rulebook), rtol=1e-12, atol=1e-12)


def rulebooks_in_both_forms(build):
    """``build()`` with the native form, then with the torch form."""
    with native.use_native(True):
        native_rulebook = build()
    with native.use_native(False):
        torch_rulebook = build()
    return native_rulebook, torch_rulebook


def assert_same_rulebook(got: RuleBook, want: RuleBook) -> None:
    assert got.counts == want.counts and got.identity_offset == want.identity_offset
    assert (got.num_inputs, got.num_outputs) == (want.num_inputs, want.num_outputs)
    torch.testing.assert_close(got.in_index, want.in_index, rtol=0, atol=0)
    torch.testing.assert_close(got.out_index, want.out_index, rtol=0, atol=0)
    if want.candidates is None:
        assert got.candidates is None
    else:
        torch.testing.assert_close(got.candidates, want.candidates, rtol=0, atol=0)


def brute_force_pairs(in_coords, out_coords, offsets) -> list[tuple[int, int, int]]:
    """(offset, input, output) of every output o and offset d with an active input at o + d."""
    where = {tuple(c): s for s, c in enumerate(in_coords.tolist())}
    return [
        (k, where[(b, i + di, j + dj)], o)
        for k, (di, dj) in enumerate(offsets)
        for o, (b, i, j) in enumerate(out_coords.tolist())
        if (b, i + di, j + dj) in where
    ]


def pairs_of(rulebook: RuleBook) -> list[tuple[int, int, int]]:
    ks = torch.repeat_interleave(torch.arange(len(rulebook.counts)), torch.tensor(rulebook.counts))
    return list(zip(ks.tolist(), rulebook.in_index.tolist(), rulebook.out_index.tolist(), strict=True))


@needs_native
@pytest.mark.parametrize(("kernel_size", "dilation"), [(3, 1), (5, 1), (3, 2)])
def test_native_submanifold_rulebook_equals_the_torch_one(kernel_size: int, dilation: int) -> None:
    grid = random_grid(seed=kernel_size + dilation, shape=(15, 13), density=0.3)
    native_rb, torch_rb = rulebooks_in_both_forms(
        lambda: submanifold_rulebook(grid.coords, grid.spatial_shape, kernel_size, dilation, grid.batch_size)
    )
    assert_same_rulebook(native_rb, torch_rb)
    offsets = kernel_offset_list(kernel_size, dilation)
    assert sorted(pairs_of(native_rb)) == sorted(brute_force_pairs(grid.coords, grid.coords, offsets))


@needs_native
@pytest.mark.parametrize("cap", [None, 1, 6])
@pytest.mark.parametrize("direction", ["into a superset", "from a superset"])
def test_native_offset_rulebook_equals_the_torch_one(cap, direction: str) -> None:
    """A disc of offsets between a structure and its voxel padding, both ways, with and without a cap
    (the torch code searches from the smaller side without one, from the outputs with one)."""
    grid = random_grid(seed=21, shape=(16, 14), density=0.15)
    padded = voxel_padding(grid)
    source, target = (grid, padded) if direction == "into a superset" else (padded, grid)
    offsets = disc_offset_list(2.5, 1.0)
    native_rb, torch_rb = rulebooks_in_both_forms(
        lambda: offset_rulebook(source.coords, target.coords, grid.spatial_shape, offsets, max_per_output=cap)
    )
    assert_same_rulebook(native_rb, torch_rb)
    if cap is None:
        assert sorted(pairs_of(native_rb)) == sorted(brute_force_pairs(source.coords, target.coords, offsets))


@needs_native
def test_native_rulebook_refuses_unsorted_coordinates() -> None:
    grid = random_grid(seed=2)
    shuffled = grid.coords.flip(0)
    with native.use_native(True), pytest.raises(RuntimeError, match="not sorted by key"):
        offset_rulebook(shuffled, grid.coords, grid.spatial_shape, kernel_offset_list(3))


@needs_native
def test_native_pairs_conv_refuses_indices_outside_the_features() -> None:
    gen = torch.Generator().manual_seed(4)
    rulebook = hand_rulebook(gen, 5, 5, [5, 3], centre=0)
    bad = RuleBook(rulebook.in_index + 3, rulebook.out_index, rulebook.counts, 5, 5, 0)  # rows 5..7 of 5
    features, weight = torch.randn(5, 2, dtype=F64), torch.randn(2, 2, 3, dtype=F64)
    with native.use_native(True), pytest.raises(RuntimeError, match=r"input index outside \[0, 5\)"):
        rulebook_conv(features, weight, bad, algorithm="pairs")


@needs_native
def test_native_pairs_conv_takes_its_counts_as_an_int64_tensor_and_checks_them() -> None:
    gen = torch.Generator().manual_seed(5)
    rulebook = hand_rulebook(gen, 5, 5, [5, 3], centre=0)
    features, weight = torch.randn(5, 2, dtype=F64), torch.randn(2, 2, 3, dtype=F64)
    call = torch.ops.radet.pairs_conv_forward
    args = (features, weight, rulebook.in_index, rulebook.out_index)
    with native.use_native(False):  # the oracle: the torch loop over the same pairs
        expected = rulebook_conv(features, weight, rulebook, algorithm="pairs")
    torch.testing.assert_close(call(*args, torch.tensor(rulebook.counts), 5, 0, None), expected)
    with pytest.raises(RuntimeError, match=r"counts must be an int64 CPU tensor \[K\]"):
        call(*args, torch.tensor(rulebook.counts, dtype=torch.int32), 5, 0, None)
    with pytest.raises(RuntimeError, match="9 pairs counted, 8 / 8 indices given"):
        call(*args, torch.tensor([5, 4]), 5, 0, None)


_NO_COMPILER_SCRIPT = """
import warnings
import torch
import torch.nn.functional as F
from radet.modules import native
from radet.modules.sparse_conv import SubMConv2d
from radet.modules.sparse_grid import SparseGrid

torch.manual_seed(0)
cells = torch.randperm(64)[:20].sort().values
coords = torch.stack([torch.zeros_like(cells), cells // 8, cells % 8], dim=1)
grid = SparseGrid(torch.randn(20, 3, dtype=torch.float64), coords, (8, 8))
conv = SubMConv2d(3, 4).double()
with warnings.catch_warnings(record=True) as caught:
    warnings.simplefilter("always")
    with torch.no_grad():
        out = conv(grid).features
        dense = F.conv2d(grid.dense(), conv.weight, conv.bias, padding=1)[0, :, coords[:, 1], coords[:, 2]].T
print("enabled", native.enabled())
print("difference", float((out - dense).abs().max()))
for warning in caught:
    if issubclass(warning.category, RuntimeWarning):
        print("warning", str(warning.message))
"""


def test_without_a_compiler_the_torch_form_runs_and_the_warning_names_the_fix(tmp_path) -> None:
    """A machine without a C++ compiler (simulated: ``CXX`` a missing program, an empty build cache): the
    first sparse op warns once that the native ops are unavailable, naming ``CXX`` and how to get a
    compiler, and computes the convolution in the torch form (equal to the dense convolution);
    ``python -m radet.modules.native`` says the same in its one line, exit status 0."""
    import os
    import subprocess
    import sys

    env = {
        **os.environ,
        "CXX": str(tmp_path / "no-such-compiler"),
        "RADET_NATIVE_DIR": str(tmp_path / "cache"),
        "RADET_NATIVE": "1",
        "OMP_NUM_THREADS": "1",
    }
    run = subprocess.run(
        [sys.executable, "-c", _NO_COMPILER_SCRIPT], env=env, capture_output=True, text=True, timeout=300
    )
    assert run.returncode == 0, run.stderr[-2000:]
    printed = [line.split(" ", 1) for line in run.stdout.splitlines()]
    assert ["enabled", "False"] in printed
    assert float(dict(printed)["difference"]) < 1e-12
    (message,) = [text for key, text in printed if key == "warning"]  # once
    assert "native ops unavailable" in message and "the torch form runs" in message
    assert "no-such-compiler" in message and "install g++" in message
    assert not any((tmp_path / "cache").rglob("*.so"))  # nothing was built
    report = subprocess.run(
        [sys.executable, "-m", "radet.modules.native"], env=env, capture_output=True, text=True, timeout=300
    )
    assert report.returncode == 0, report.stderr[-2000:]
    assert report.stdout.startswith("torch form: the native ops did not build: CXX=")
    assert "install g++" in report.stdout
