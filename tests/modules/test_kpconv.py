"""KPConv, the radius neighbour search and the grid (lattice) neighbourhoods against brute force:
python loops over every support, and all-pairs distance matrices in float64.

Tests taking ``device`` run the op there (CPU, and CUDA when present) and the brute force on the CPU.
"""

from __future__ import annotations

import math

import pytest
import torch

from radet.modules import native
from radet.modules.graph_mode import graph_mode, in_graph_mode
from radet.modules.kpconv import KPConv, SparseKPConv, kernel_points, radius_neighbors, radius_pairs
from radet.modules.rulebook import disc_offsets, lookup_sorted, offset_rulebook
from radet.modules.sparse import BEVGrid, SparseGrid, voxel_padding

F64 = torch.float64


def brute_neighbors(q_xy, q_b, s_xy, s_b, radius, max_nb=None) -> list[list[int]]:
    """For each query: supports of its batch within radius (inclusive), nearest first, ties by index,
    at most max_nb (None: all), padded with len(s_xy) to max_nb (None: not padded)."""
    q_xy, q_b, s_xy, s_b = q_xy.tolist(), q_b.tolist(), s_xy.tolist(), s_b.tolist()
    result = []
    for (qx, qy), qb in zip(q_xy, q_b, strict=True):
        cands = []
        for s, ((sx, sy), sb) in enumerate(zip(s_xy, s_b, strict=True)):
            d2 = (sx - qx) * (sx - qx) + (sy - qy) * (sy - qy)
            if sb == qb and d2 <= radius * radius:
                cands.append((d2, s))
        chosen = [s for _, s in sorted(cands)[:max_nb]]
        result.append(chosen + [len(s_xy)] * ((max_nb or 0) - len(chosen)))
    return result


def brute_kpconv(q_xy, q_b, s_xy, s_b, feats, weight, kp, radius, sigma, max_nb=None) -> torch.Tensor:
    """out(q) = sum over the supports within r (the nearest max_nb) of sum_k h_ik W_k^T f_i (loops)."""
    rows = []
    for q, nbrs in enumerate(brute_neighbors(q_xy, q_b, s_xy, s_b, radius, max_nb)):
        acc = torch.zeros(weight.shape[2], dtype=weight.dtype)
        for s in nbrs:
            if s == len(s_xy):
                continue
            for k in range(kp.shape[0]):
                dx = float(s_xy[s, 0] - q_xy[q, 0] - kp[k, 0])
                dy = float(s_xy[s, 1] - q_xy[q, 1] - kp[k, 1])
                h = max(0.0, 1.0 - math.sqrt(dx * dx + dy * dy) / sigma)
                if h > 0:
                    acc = acc + h * (feats[s] @ weight[k])
        rows.append(acc)
    return torch.stack(rows)


def random_clouds(seed: int, n_q: int, n_s: int, batch_size: int, extent: float, dtype=F64):
    gen = torch.Generator().manual_seed(seed)
    centres = torch.rand(4, 2, generator=gen, dtype=dtype) * extent
    s_xy = centres[torch.randint(0, 4, (n_s,), generator=gen)] + torch.randn(
        n_s, 2, generator=gen, dtype=dtype
    )
    q_xy = centres[torch.randint(0, 4, (n_q,), generator=gen)] + torch.randn(
        n_q, 2, generator=gen, dtype=dtype
    )
    s_b = torch.randint(0, batch_size, (n_s,), generator=gen)
    q_b = torch.randint(0, batch_size, (n_q,), generator=gen)
    return q_xy, q_b, s_xy, s_b


# ------------------------------------------------------------------------------------------------
def test_kernel_points_layout() -> None:
    a = kernel_points(15, radius=1.0, seed=0, dtype=F64)
    assert a.shape == (15, 2)
    assert torch.equal(a, kernel_points(15, radius=1.0, seed=0, dtype=F64))  # deterministic
    assert not torch.equal(a, kernel_points(15, radius=1.0, seed=1, dtype=F64))
    torch.testing.assert_close(kernel_points(15, radius=3.75, seed=0, dtype=F64), 3.75 * a)
    assert a[0].tolist() == [0.0, 0.0]
    norms = a.norm(dim=1)
    assert norms.max() <= 1.0 + 1e-12 and norms[1:].min() > 0.2
    assert abs(norms[1:].mean().item() - 2 / 3) < 1e-9
    dist = torch.cdist(a, a) + torch.eye(15, dtype=F64) * 10
    assert dist.min() > 0.3  # spread: 15 points in the unit disc, none clumped
    # Repulsion spreads them out in angle too: the free points' centroid is near the centre.
    assert a[1:].mean(0).norm() < 0.1
    b = kernel_points(15, radius=2.0, dimension=3, seed=0, dtype=F64)
    assert b.shape == (15, 3) and b.norm(dim=1).max() <= 2.0 + 1e-12


def test_radius_neighbors_equals_brute_force(graph: bool, device) -> None:
    q_xy, q_b, s_xy, s_b = random_clouds(0, 60, 200, batch_size=3, extent=8.0)
    r = 1.5
    # exactly at the radius (exact in binary), and a query with nobody around
    s_xy[0] = torch.tensor([103.5, 3.0], dtype=F64)
    q_xy[0] = torch.tensor([102.0, 3.0], dtype=F64)
    s_b[0], q_b[0] = 1, 1
    q_xy[1] = torch.tensor([-500.0, -500.0], dtype=F64)
    expected_all = brute_neighbors(q_xy, q_b, s_xy, s_b, r)
    widest = max(len(row) for row in expected_all)
    assert widest > 4  # truncation is exercised below
    on = [t.to(device) for t in (q_xy, q_b, s_xy, s_b)]
    for max_nb in (4, 64, None):
        got = radius_neighbors(*on, r, max_nb)
        columns = max_nb or widest  # None: as wide as the largest neighbourhood
        assert got.dtype == torch.int64 and got.shape == (60, columns) and got.device == on[0].device
        assert got.tolist() == brute_neighbors(q_xy, q_b, s_xy, s_b, r, columns)
    assert 0 in got[0].tolist()  # the point at exactly r counts
    assert got[1].tolist() == [200] * widest
    pairs = radius_pairs(*on, r)
    assert pairs.candidates.tolist() == [len(row) for row in expected_all]
    by_query = [[] for _ in range(60)]
    for q, s, rank in zip(pairs.query.tolist(), pairs.support.tolist(), pairs.rank.tolist(), strict=True):
        assert rank == len(by_query[q])
        by_query[q].append(s)
    assert by_query == expected_all


def test_radius_neighbors_no_cross_batch_and_empty_sets(graph: bool) -> None:
    xy = torch.tensor([[0.0, 0.0], [0.1, 0.0]])
    got = radius_neighbors(xy, torch.tensor([0, 1]), xy, torch.tensor([0, 1]), 1.0, 3)
    assert got.tolist() == [[0, 2, 2], [1, 2, 2]]
    assert radius_neighbors(
        xy, torch.tensor([0, 1]), xy[:0], torch.tensor([], dtype=torch.int64), 1.0, 2
    ).tolist() == [
        [0, 0],
        [0, 0],
    ]
    with pytest.raises(ValueError, match="non-finite"):
        radius_neighbors(
            torch.tensor([[float("nan"), 0.0]]), torch.tensor([0]), xy, torch.tensor([0, 0]), 1.0, 2
        )


def test_radius_neighbors_memory_is_not_quadratic(max_numel_mode) -> None:
    gen = torch.Generator().manual_seed(0)
    n = 20000
    xy = torch.rand(n, 2, generator=gen) * 1000.0  # about 0.3 points within 2 m of each point
    batch = torch.randint(0, 4, (n,), generator=gen)
    with max_numel_mode() as mode:
        radius_neighbors(xy, batch, xy, batch, 2.0)
    assert mode.max_numel <= 20 * n  # never anything like n * n = 4e8


@pytest.mark.parametrize("max_nb", [None, 6])
def test_kpconv_equals_brute_force_and_gradients(max_nb, caplog, graph: bool, device) -> None:
    q_xy, q_b, s_xy, s_b = random_clouds(1, 14, 40, batch_size=2, extent=3.0)
    r = 1.25
    s_xy[0], q_xy[0], s_b[0], q_b[0] = (
        torch.tensor([1.25, 0.5], dtype=F64),
        torch.tensor([0.0, 0.5], dtype=F64),
        0,
        0,
    )
    q_xy[1] = torch.tensor([50.0, 50.0], dtype=F64)  # no neighbours
    conv = KPConv(3, 4, radius=r, sigma=0.6 * r, max_neighbors=max_nb).double().to(device)
    feats = torch.randn(40, 3, dtype=F64).to(device).requires_grad_()
    with caplog.at_level("WARNING"):
        out = conv(*(t.to(device) for t in (q_xy, q_b, s_xy, s_b)), feats)
    assert out.device == feats.device
    weight_o = conv.weight.detach().cpu().clone().requires_grad_()
    feats_o = feats.detach().cpu().clone().requires_grad_()
    kernel = conv.kernel_points.cpu()
    expected = brute_kpconv(q_xy, q_b, s_xy, s_b, feats_o, weight_o, kernel, r, 0.6 * r, max_nb)
    out = out.cpu()
    torch.testing.assert_close(out, expected, rtol=1e-10, atol=1e-10)
    assert out[1].abs().max() == 0 and out.abs().sum(1).gt(0).sum() >= 10
    nbrs = brute_neighbors(q_xy, q_b, s_xy, s_b, r)
    assert max(len(row) for row in nbrs) > 6  # a cap of 6 truncates
    assert 0 in nbrs[0]  # the support at exactly r is a neighbour
    summary = conv.last_neighborhood.summary()
    assert summary["max"] == (max_nb or max(len(row) for row in nbrs))
    truncated = sum(len(row) > 6 for row in nbrs) / len(nbrs) if max_nb else 0.0
    assert summary["truncated"] == pytest.approx(truncated)
    assert ("truncates" in caplog.text) == (max_nb is not None)  # a cap that cuts is reported
    probe = torch.randn(out.shape, dtype=F64)
    (out * probe).sum().backward()
    (expected * probe).sum().backward()
    torch.testing.assert_close(feats.grad.cpu(), feats_o.grad, rtol=1e-10, atol=1e-10)
    torch.testing.assert_close(conv.weight.grad.cpu(), weight_o.grad, rtol=1e-10, atol=1e-10)
    assert conv.weight.grad.abs().sum() > 0


def test_kpconv_init_and_defaults() -> None:
    conv = KPConv(32, 64, radius=3.75)
    assert conv.weight.shape == (15, 32, 64) and conv.sigma == pytest.approx(
        3.75 * 1.2 / 2.5
    )  # KP_extent / conv_radius
    assert conv.weight.abs().max() <= 1 / math.sqrt(32 * 64)  # kaiming_uniform(a=sqrt(5)), fan_in = 32*64
    assert conv.max_neighbors is None and conv.kernel_points.norm(dim=1).max() <= 3.75
    with pytest.raises(ValueError, match="max_neighbors"):
        KPConv(3, 4, radius=1.0, max_neighbors=0)


# ------------------------------------------------------------------------------------------------
# KPConv on a sparse grid: the lattice neighbourhood (a disc of offsets) and the offset table

# Odd numbers of cells (24 x 22 at 0.5 m), so that strides 2-16 have partial cells at the edges.
GEOMETRY = BEVGrid(x_min=-6, x_max=6, y_min=-5, y_max=6, cell_size=0.5)


def random_sites(seed: int, stride: int, batch_size: int = 3, density: float = 0.25) -> torch.Tensor:
    """[M, 3] sorted sites at ``stride``, with every corner of every sample's grid occupied."""
    gen = torch.Generator().manual_seed(seed)
    h, w = GEOMETRY.shape(stride)
    occ = torch.rand(batch_size, h, w, generator=gen) < density
    occ[:, 0, 0] = occ[:, -1, -1] = occ[:, 0, -1] = occ[:, -1, 0] = True  # grid edges, batch boundaries
    return occ.nonzero()


def brute_pairs(out_coords, in_coords, stride: int, radius: float) -> set[tuple[int, int]]:
    """{(output row, input row)}: same sample, cell centres (float64) within radius, rim included."""
    c_out = GEOMETRY.cell_centres(out_coords[:, 1:], stride, dtype=F64)
    c_in = GEOMETRY.cell_centres(in_coords[:, 1:], stride, dtype=F64)
    d2 = (c_out[:, None, :] - c_in[None, :, :]).square().sum(-1)
    near = (d2 <= radius * radius) & (out_coords[:, None, 0] == in_coords[None, :, 0])
    return {tuple(p) for p in near.nonzero().tolist()}


def rule_pairs(rulebook) -> set[tuple[int, int]]:
    return set(zip(rulebook.out_index.tolist(), rulebook.in_index.tolist(), strict=True))


@pytest.mark.parametrize("stride", [1, 2, 4, 8, 16])
def test_grid_neighbourhoods_equal_a_brute_force_radius_search(stride: int, device) -> None:
    coords = random_sites(stride, stride)
    shape = GEOMETRY.shape(stride)
    spacing = GEOMETRY.cell_size * stride
    # 3.75 m (the paper's DPVC radius), radii on lattice points (rim exactly representable), tiny
    for radius in (3.75, 3.0 * spacing, 5.0 * spacing, 0.1):
        offsets = disc_offsets(radius, spacing)
        expected = brute_pairs(coords, coords, stride, radius)
        on_device = coords.to(device)  # identity: the same tensor as inputs and outputs
        rb = offset_rulebook(on_device, on_device, shape, offsets.to(device), identity=True)
        assert rb.in_index.device == rb.out_index.device == on_device.device
        assert rule_pairs(rb) == expected  # every site within r, none outside
        assert rb.num_pairs == len(expected)  # no pair twice
        assert rb.identity_offset == 0 and offsets[0].tolist() == [0, 0]
        d = offsets.double().norm(dim=1)
        assert bool((d[1:] >= d[:-1]).all())  # nearest first
    # from a subset of the sites into a superset (the zero-skipping layers of a DPVC block)
    sub = coords[torch.arange(len(coords)) % 3 == 0]
    grid = SparseGrid(torch.zeros(len(sub), 0, dtype=F64), sub, shape, stride, 3)
    padded = voxel_padding(grid)
    rb = offset_rulebook(sub.to(device), padded.coords.to(device), shape, disc_offsets(3.75, spacing))
    assert rule_pairs(rb) == brute_pairs(padded.coords, sub, stride, 3.75)


def test_grid_neighbourhood_cap_keeps_the_nearest() -> None:
    coords = random_sites(0, 1, density=0.5)
    shape = GEOMETRY.shape(1)
    radius, cap = 1.6, 5
    rb = offset_rulebook(coords, coords, shape, disc_offsets(radius, 0.5), max_per_output=cap)
    centres = GEOMETRY.cell_centres(coords[:, 1:], 1, dtype=F64)
    expected = brute_neighbors(centres, coords[:, 0], centres, coords[:, 0], radius, cap)
    got = {(o, i) for o, i in rule_pairs(rb)}
    assert got == {(q, s) for q, row in enumerate(expected) for s in row if s < len(coords)}
    full = brute_neighbors(centres, coords[:, 0], centres, coords[:, 0], radius)
    assert rb.candidates.tolist() == [len(row) for row in full]
    assert max(len(row) for row in full) > cap


def _sparse_kpconv_case(stride: int, seed: int = 3, device: torch.device | str = "cpu"):
    """(grid on ``device``, its cell centres and batch indices on the CPU)."""
    coords = random_sites(seed, stride, batch_size=2, density=0.3)
    gen = torch.Generator().manual_seed(seed)
    feats = torch.randn(len(coords), 3, generator=gen, dtype=F64)
    grid = SparseGrid(feats.to(device), coords.to(device), GEOMETRY.shape(stride), stride, 2)
    return grid, GEOMETRY.cell_centres(coords[:, 1:], stride, dtype=F64), coords[:, 0]


def _in_graph_mode_if(form: str, request: pytest.FixtureRequest) -> None:
    """Enter graph mode for the rest of the test when ``form`` is "graph" (the native ops' pairs where they
    build) or "graph-torch" (the torch form's neighbour tables), left at its end."""
    if form.startswith("graph"):
        for mode in (graph_mode(), native.use_native(False if form == "graph-torch" else None)):
            mode.__enter__()
            request.addfinalizer(lambda mode=mode: mode.__exit__(None, None, None))


@pytest.mark.parametrize("form", ["disc", "graph", "graph-torch"])
@pytest.mark.parametrize(("stride", "max_nb"), [(1, None), (2, None), (1, 7), (8, None)])
def test_sparse_kpconv_equals_brute_force_kpconv(
    stride: int, max_nb, form: str, caplog, request, device
) -> None:
    grid, xy, b = _sparse_kpconv_case(stride, device=device)
    r = 2.25
    _in_graph_mode_if(form, request)
    conv = SparseKPConv(3, 5, radius=r, max_neighbors=max_nb).double().to(device)
    if in_graph_mode() and max_nb is not None:  # graph mode (export) takes whole neighbourhoods only
        with pytest.raises(ValueError, match="max_neighbors=null"):
            conv(grid, GEOMETRY)
        return
    feats = grid.features.clone().requires_grad_()
    with caplog.at_level("WARNING"):
        out = conv(grid.replace_features(feats), GEOMETRY)
    assert out.coords is grid.coords and out.features.shape == (grid.num_sites, 5)
    weight_o = conv.weight.detach().cpu().clone().requires_grad_()
    feats_o = grid.features.detach().cpu().clone().requires_grad_()
    kernel = conv.kernel_points.cpu()
    expected = brute_kpconv(xy, b, xy, b, feats_o, weight_o, kernel, r, conv.sigma, max_nb)
    torch.testing.assert_close(out.features.cpu(), expected, rtol=1e-10, atol=1e-10)
    probe = torch.randn(expected.shape, dtype=F64)
    (out.features * probe.to(device)).sum().backward()
    (expected * probe).sum().backward()
    torch.testing.assert_close(feats.grad.cpu(), feats_o.grad, rtol=1e-10, atol=1e-10)
    torch.testing.assert_close(conv.weight.grad.cpu(), weight_o.grad, rtol=1e-10, atol=1e-10)
    if in_graph_mode():  # the neighbourhood report is the eager forms' (graph mode refuses a cap)
        assert conv.last_neighborhood is None
        return
    counts = [len(row) for row in brute_neighbors(xy, b, xy, b, r)]
    assert conv.last_neighborhood.within_radius.tolist() == counts
    summary = conv.last_neighborhood.summary()
    truncated = sum(c > max_nb for c in counts) / len(counts) if max_nb else 0.0
    assert summary["truncated"] == pytest.approx(truncated) and (truncated > 0) == (max_nb is not None)
    assert ("truncates" in caplog.text) == (max_nb is not None)


@pytest.mark.parametrize(
    ("form", "max_nb"),
    [("disc", None), ("disc", 7), ("graph", None), ("graph-torch", None)],
)
def test_sparse_kpconv_into_a_padded_grid_reads_only_the_unpadded_sites(
    max_nb, form: str, request, device
) -> None:
    grid, _, _ = _sparse_kpconv_case(1, seed=5, device=device)
    padded = voxel_padding(grid)  # zeros at the new sites
    _in_graph_mode_if(form, request)
    conv = SparseKPConv(3, 4, radius=1.8, max_neighbors=max_nb).double().to(device)
    feats = grid.features.clone().requires_grad_()
    skipping = conv(grid.replace_features(feats), GEOMETRY, into=padded)
    plain = conv(padded, GEOMETRY)
    assert skipping.coords is padded.coords
    torch.testing.assert_close(skipping.features, plain.features, rtol=1e-10, atol=1e-10)
    # and the weight gradient is the padded grid's (the plain form is checked against brute force above)
    probe = torch.randn(plain.features.shape, dtype=F64, device=device)
    (skipping.features * probe).sum().backward()
    skipping_grad, conv.weight.grad = conv.weight.grad.clone(), None
    padded_feats = padded.features.clone().requires_grad_()
    (conv(padded.replace_features(padded_feats), GEOMETRY).features * probe).sum().backward()
    torch.testing.assert_close(skipping_grad, conv.weight.grad, rtol=1e-10, atol=1e-10)
    # ... and so is the features' gradient, at the unpadded sites
    at_grid_sites = lookup_sorted(padded.keys(), grid.keys())
    torch.testing.assert_close(feats.grad, padded_feats.grad[at_grid_sites], rtol=1e-10, atol=1e-10)
    # the skipping rule book gathers only from the unpadded sites
    rb, _ = conv.rulebook(grid, GEOMETRY, into=padded)
    pairs = (rb.pairs_per_output().sum(), conv.rulebook(padded, GEOMETRY)[0].pairs_per_output().sum())
    assert rb.num_inputs == grid.num_sites and pairs[0] < pairs[1]


def test_sparse_kpconv_influences_follow_loaded_kernel_points_not_in_place_broadcasts() -> None:
    """The influence table is memoised: DDP's per-forward buffer broadcast (same values, in place) keeps
    it, a state dict with other kernel points replaces it (brute force with the loaded points)."""
    grid, xy, b = _sparse_kpconv_case(1)
    conv = SparseKPConv(3, 5, radius=2.25).double()
    first = conv(grid, GEOMETRY).features
    table = conv.influences(0.5, grid.features.device, torch.float64)[1]
    conv.kernel_points.copy_(conv.kernel_points.clone())  # what a broadcast does
    assert conv.influences(0.5, grid.features.device, torch.float64)[1] is table
    other = SparseKPConv(3, 5, radius=2.25, seed=7).double()
    state = {**conv.state_dict(), "kernel_points": other.kernel_points}
    conv.load_state_dict(state)
    out = conv(grid, GEOMETRY).features
    expected = brute_kpconv(
        xy, b, xy, b, grid.features, conv.weight.detach(), other.kernel_points, 2.25, conv.sigma
    )
    torch.testing.assert_close(out, expected, rtol=1e-10, atol=1e-10)
    assert not torch.allclose(out, first)


def test_sparse_kpconv_rulebook_is_shared_and_memoised() -> None:
    grid, _, _ = _sparse_kpconv_case(2)
    a, b = SparseKPConv(3, 5, radius=2.25).double(), SparseKPConv(5, 5, radius=2.25).double()
    out = a(grid, GEOMETRY)
    n_cached = len(grid.cache)
    b(out, GEOMETRY)
    assert len(grid.cache) == n_cached  # the second layer on the same structure reuses it
    assert a.rulebook(grid, GEOMETRY)[0] is b.rulebook(out, GEOMETRY)[0]
    padded = voxel_padding(grid)
    a(padded, GEOMETRY)
    assert len(padded.cache) >= 1 and padded.cache is not grid.cache


def test_sparse_kpconv_backward_keeps_the_features_not_the_gathered_pairs() -> None:
    """A 177-offset disc gathers each input ~dozens of times; autograd must not keep those copies
    (the layer keeps the features and W')."""
    geometry = BEVGrid(x_min=-10, x_max=10, y_min=-10, y_max=10, cell_size=0.5)
    gen = torch.Generator().manual_seed(0)
    occ = torch.rand(1, 40, 40, generator=gen) < 0.4
    coords = occ.nonzero()
    feats = torch.randn(len(coords), 16, generator=gen, requires_grad=True)
    grid = SparseGrid(feats, coords, (40, 40), 1, 1)
    conv = SparseKPConv(16, 16, radius=3.75)
    saved: list[int] = []

    def pack(t: torch.Tensor) -> torch.Tensor:
        saved.append(t.numel())
        return t

    with torch.autograd.graph.saved_tensors_hooks(pack, lambda t: t):
        out = conv(grid, geometry)
    rulebook, _ = conv.rulebook(grid, geometry)
    assert rulebook.num_pairs > 40 * len(coords)  # each input is read over 40 times
    bound = 2 * feats.numel() + 2 * rulebook.kernel_volume * 16 * 16  # features, W' = h @ W, factors
    assert sum(saved) <= bound
    assert rulebook.num_pairs * 16 > 2 * bound  # what keeping the gathered inputs would take
    out.features.sum().backward()
    assert feats.grad is not None and conv.weight.grad is not None
