"""``python -m radet.bench sparse``: the like-for-like spconv comparison at a tiny size (dense
``F.conv2d`` as the oracle; the spconv half runs only where spconv is installed, CI has none)."""

from __future__ import annotations

import pytest
import torch
import torch.nn.functional as F

from radet.bench import _spconv, sparse
from radet.modules import native
from radet.modules.sparse_conv import SubMConv2d
from radet.modules.sparse_grid import SparseGrid

HAS_SPCONV = not isinstance(_spconv.load_spconv(torch.device("cpu")), str)  # importable, not just found
needs_spconv = pytest.mark.skipif(not HAS_SPCONV, reason="spconv not installed (pip install -e .[bench])")
#: radet's rows of the comparison: its default form, and its torch form beside the native one
RADET_FORMS = ("radet", _spconv.TORCH_FORM) if native.enabled() else ("radet",)


def tiny_grid(seed: int = 0, batch_size: int = 2, shape: tuple[int, int] = (9, 7)) -> SparseGrid:
    """A small random structure, corners included, on a non-square grid (so an i/j swap would show);
    its coords are ``torch.nonzero``'s column-major tensor (spconv needs its indices made row-major)."""
    gen = torch.Generator().manual_seed(seed)
    occ = torch.rand(batch_size, *shape, generator=gen) < 0.35
    occ[:, 0, 0] = occ[:, -1, -1] = occ[:, 0, -1] = occ[:, -1, 0] = True
    coords = occ.nonzero()  # row-major over (b, i, j): sorted by linear key
    feats = torch.randn(coords.shape[0], 32, generator=gen)
    return SparseGrid(feats, coords, shape, 1, batch_size)


def dense_oracle(grid: SparseGrid, conv: SubMConv2d) -> tuple[torch.Tensor, ...]:
    """(out [M, C_out], grad of the features, grad of the weight) of F.conv2d on the dense grid read at
    the sites, loss = sum of the outputs at the sites."""
    feats = grid.features.detach().clone().requires_grad_()
    weight = conv.weight.detach().clone().requires_grad_()
    dense = grid.replace_features(feats).dense()
    full = F.conv2d(dense, weight, conv.bias.detach(), padding=conv.kernel_size // 2)
    b, i, j = grid.coords.unbind(1)
    out = full[b, :, i, j]
    out.sum().backward()
    return out.detach(), feats.grad, weight.grad


def test_comparison_runs_without_spconv(capsys: pytest.CaptureFixture[str]) -> None:
    grid, conv = tiny_grid(), SubMConv2d(32, 64)
    threads = torch.get_num_threads()
    comparison = _spconv.compare(grid, conv, None, repeats=2, warmup=1)
    assert torch.get_num_threads() == threads  # restored after the one-thread comparison
    assert comparison.agreement is None and list(comparison.times) == ["radet", *RADET_FORMS[1:]]
    for lib in RADET_FORMS:
        assert set(comparison.times[lib]) == set(_spconv.CELLS)
        assert all(0 < best <= median for median, best in comparison.times[lib].values())
    assert _spconv.ratios(comparison) is None and _spconv.target_met([comparison]) is None
    _spconv.print_comparisons([comparison], "not available (test)")
    printed = capsys.readouterr().out
    assert "like-for-like SubMConv 3x3 32 -> 64" in printed and "no spconv times" in printed


@pytest.mark.parametrize("library", RADET_FORMS)
def test_radet_cells_compute_the_dense_convolution(library: str) -> None:
    grid, conv = tiny_grid(1), SubMConv2d(32, 64)
    out, grad_f, grad_w = dense_oracle(grid, conv)
    cells = _spconv.cell_functions(grid, conv, None)[library]
    torch.testing.assert_close(cells["warm fwd"]().features, out)
    torch.testing.assert_close(cells["cold fwd"]().features, out)
    conv.zero_grad(set_to_none=True)
    cells["cold fwd+bwd"]()
    torch.testing.assert_close(conv.weight.grad, grad_w, rtol=1e-4, atol=1e-4)
    conv.zero_grad(set_to_none=True)
    grid_g = grid.replace_features(grid.features.clone().requires_grad_())
    conv(grid_g).features.sum().backward()
    torch.testing.assert_close(grid_g.features.grad, grad_f, rtol=1e-4, atol=1e-4)


def test_target_verdict_from_the_medians() -> None:
    def comparison(radet: float, spconv: float) -> _spconv.Comparison:
        times = {
            lib: dict.fromkeys(_spconv.CELLS, (t, t / 2)) for lib, t in (("radet", radet), ("spconv", spconv))
        }
        return _spconv.Comparison("SubMConv 3x3 32 -> 64", 1, 10, None, times)

    faster, slower = comparison(1.0, 2.0), comparison(3.0, 2.0)
    assert _spconv.ratios(faster) == dict.fromkeys(_spconv.CELLS, (0.5, 0.5))
    assert _spconv.target_met([faster]) is True
    assert _spconv.target_met([faster, slower]) is False
    assert _spconv.target_met([comparison(2.0, 2.0)]) is True  # equal is "<="


@needs_spconv
def test_spconv_matches_radet_and_the_dense_oracle() -> None:
    spconv = _spconv.load_spconv(torch.device("cpu"))
    assert not isinstance(spconv, str), spconv
    grid, conv = tiny_grid(2, batch_size=3), SubMConv2d(32, 64)
    out, grad_f, grad_w = dense_oracle(grid, conv)
    comparison = _spconv.compare(grid, conv, spconv, repeats=1, warmup=0)
    agreement = comparison.agreement
    assert agreement is not None and agreement.ok, agreement
    assert agreement.warm_reuses_indices
    assert set(comparison.times) == {*RADET_FORMS, "spconv"}
    # spconv's layer (radet's weight in its layout) against the oracle, at one thread
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        with _spconv.cpu_backward_workaround(spconv):
            layer = _spconv.spconv_layer(spconv, conv)
            feats = grid.features.clone().requires_grad_()
            sp_out = layer(_spconv.spconv_tensor(spconv, grid, feats)).features
            sp_out.sum().backward()
    finally:
        torch.set_num_threads(threads)
    torch.testing.assert_close(sp_out.detach(), out)
    torch.testing.assert_close(feats.grad, grad_f, rtol=1e-4, atol=1e-4)
    torch.testing.assert_close(layer.weight.grad.permute(0, 3, 1, 2), grad_w, rtol=1e-4, atol=1e-4)


def test_sparse_benchmark_main_tiny(capsys: pytest.CaptureFixture[str]) -> None:
    status = sparse.main(["--batch", "1", "--sites", "40", "--repeats", "1", "--warmup", "0"])
    printed = capsys.readouterr().out
    assert status == 0
    assert "== like-for-like SubMConv 3x3 32 -> 64 against spconv" in printed
    assert "target: radet's warm and cold times <= spconv's" in printed
    if HAS_SPCONV:
        assert "radet/spconv" in printed and "-> agree" in printed
