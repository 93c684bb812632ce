"""Sparse grid ops against independent oracles: dense F.conv2d / F.max_pool2d and hand-built cases.

Tests taking ``device`` run the op there (CPU, and CUDA when present) and the oracle on the CPU.
"""

from __future__ import annotations

import math
from collections.abc import Iterator

import pytest
import torch
import torch.nn.functional as F

import radet.modules.sparse_conv as sparse_conv
from radet.modules.graph_mode import graph_mode
from radet.modules.native import use_native
from radet.modules.sparse import (
    BEVGrid,
    SparseBatchNorm,
    SparseConv2d,
    SparseGrid,
    SparseMaxPool2d,
    SparseReLU,
    SparseUnpool,
    SubMConv2d,
    submanifold_rulebook,
    voxel_padding,
)

F64 = torch.float64


def random_grid(
    seed: int,
    batch_size: int = 3,
    shape: tuple[int, int] = (13, 11),
    density: float = 0.25,
    channels: int = 4,
    stride: int = 1,
    dtype: torch.dtype = F64,
    device: torch.device | str = "cpu",
) -> SparseGrid:
    """Random structure (with neighbours, border and corner sites), built from shuffled coords on the
    CPU, then moved to ``device``."""
    gen = torch.Generator().manual_seed(seed)
    occ = torch.rand(batch_size, *shape, generator=gen) < density
    occ[:, 0, 0] = occ[:, -1, -1] = occ[:, 0, -1] = True  # corners
    occ[0, -1, shape[1] // 2] = occ[-1, shape[0] // 2, 0] = True  # borders
    coords = occ.nonzero()
    perm = torch.randperm(coords.shape[0], generator=gen)
    feats = torch.randn(coords.shape[0], channels, generator=gen, dtype=dtype)
    grid = SparseGrid.from_coords(feats[perm], coords[perm], shape, stride, batch_size)
    return SparseGrid(grid.features.to(device), grid.coords.to(device), shape, stride, batch_size)


def on_cpu(grid: SparseGrid, features: torch.Tensor | None = None) -> SparseGrid:
    """A CPU copy of ``grid`` (for the dense oracles), with ``features`` if given."""
    features = grid.features.detach().cpu() if features is None else features
    return SparseGrid(features, grid.coords.cpu(), grid.spatial_shape, grid.stride, grid.batch_size)


def read_at(dense: torch.Tensor, coords: torch.Tensor) -> torch.Tensor:
    """[B, C, H, W] dense values at sites [M, 3] -> [M, C]."""
    return dense[coords[:, 0], :, coords[:, 1], coords[:, 2]]


def site_set(coords: torch.Tensor) -> list[tuple[int, int, int]]:
    return [tuple(c) for c in coords.tolist()]


def is_sorted_by_key(grid: SparseGrid) -> bool:
    h, w = grid.spatial_shape
    keys = [(b * h + i) * w + j for b, i, j in grid.coords.tolist()]
    return all(a < b for a, b in zip(keys, keys[1:], strict=False))


# ------------------------------------------------------------------------------------------------
# Geometry and construction


def test_bev_grid_cells_and_centres() -> None:
    g = BEVGrid()
    assert g.shape() == (240, 240) and g.shape(2) == (120, 120) and g.shape(3) == (80, 80)
    assert BEVGrid(x_min=0, x_max=10, y_min=-2, y_max=3, cell_size=0.5).shape() == (20, 10)
    xy = torch.tensor([[-60.0, -60.0], [-59.5, -59.75], [59.99, 0.0], [0.0, 0.24], [0.0, 0.25]])
    assert g.cell_of(xy).tolist() == [[0, 0], [1, 0], [239, 120], [120, 120], [120, 120]]
    assert g.cell_of(xy, stride=2).tolist() == [[0, 0], [0, 0], [119, 60], [60, 60], [60, 60]]
    centres = g.cell_centres(torch.tensor([[0, 0], [239, 120]]))
    assert centres.tolist() == [[-59.75, -59.75], [59.75, 0.25]]
    assert g.cell_centres(torch.tensor([[0, 1]]), stride=2).tolist() == [[-59.5, -58.5]]
    out = torch.tensor([[60.0, 0.0], [0.0, -60.01], [float("nan"), 0.0], [-60.0, 59.999]])
    assert g.in_range(out).tolist() == [False, False, False, True]
    # random points: cell (i, j) covers [x_min + i s, x_min + (i + 1) s)
    gen = torch.Generator().manual_seed(0)
    pts = torch.rand(200, 2, generator=gen, dtype=F64) * 120 - 60
    for (x, y), (i, j) in zip(pts.tolist(), g.cell_of(pts).tolist(), strict=True):
        assert -60 + i * 0.5 <= x < -60 + (i + 1) * 0.5 and -60 + j * 0.5 <= y < -60 + (j + 1) * 0.5
    with pytest.raises(ValueError, match="whole number"):
        BEVGrid(x_max=60.2)


def test_from_points_sites_and_map(device) -> None:
    g = BEVGrid(x_min=-4, x_max=4, y_min=-2, y_max=3, cell_size=0.5)
    gen = torch.Generator().manual_seed(1)
    xy = torch.rand(300, 2, generator=gen) * torch.tensor([10.0, 7.0]) - torch.tensor([5.0, 3.0])
    batch = torch.randint(0, 3, (300,), generator=gen)
    res = SparseGrid.from_points(xy.to(device), batch.to(device), g, batch_size=3)
    assert res.grid.coords.device == res.point_to_cell.device == xy.to(device).device
    h, w = g.shape()
    inside = [(-4 <= x < 4) and (-2 <= y < 3) for x, y in xy.tolist()]
    expected = sorted(
        {
            (b, math.floor((x + 4) / 0.5), math.floor((y + 2) / 0.5))
            for (x, y), b, ok in zip(xy.tolist(), batch.tolist(), inside, strict=True)
            if ok
        },
        key=lambda c: (c[0] * h + c[1]) * w + c[2],
    )
    assert site_set(res.grid.coords) == expected
    assert res.in_range.tolist() == inside
    assert res.grid.features.shape == (len(expected), 0) and res.grid.spatial_shape == (h, w)
    for n, ((x, y), b) in enumerate(zip(xy.tolist(), batch.tolist(), strict=True)):
        cell = int(res.point_to_cell[n])
        if inside[n]:
            assert expected[cell] == (b, math.floor((x + 4) / 0.5), math.floor((y + 2) / 0.5))
        else:
            assert cell == -1
    with pytest.raises(ValueError, match="batch_index"):
        SparseGrid.from_points(xy, batch, g, batch_size=2)


def test_from_coords_sorts_dense_and_rejects_duplicates() -> None:
    coords = torch.tensor([[1, 0, 2], [0, 2, 1], [0, 0, 3]])
    feats = torch.tensor([[1.0], [2.0], [3.0]])
    grid = SparseGrid.from_coords(feats, coords, (3, 4), batch_size=2)
    assert grid.coords.tolist() == [[0, 0, 3], [0, 2, 1], [1, 0, 2]]
    assert grid.features[:, 0].tolist() == [3.0, 2.0, 1.0]
    expected = torch.zeros(2, 1, 3, 4)
    expected[0, 0, 0, 3], expected[0, 0, 2, 1], expected[1, 0, 0, 2] = 3.0, 2.0, 1.0
    assert torch.equal(grid.dense(), expected)
    with pytest.raises(ValueError, match="duplicate"):
        SparseGrid.from_coords(torch.zeros(2, 1), torch.tensor([[0, 1, 1], [0, 1, 1]]), (3, 4))
    with pytest.raises(ValueError, match="outside"):
        SparseGrid.from_coords(torch.zeros(1, 1), torch.tensor([[0, 3, 0]]), (3, 4))


# ------------------------------------------------------------------------------------------------
# Submanifold convolution


@pytest.fixture(params=["table", "pairs", "pairs-torch", "graph", "graph-torch"])
def conv_path(request: pytest.FixtureRequest, monkeypatch: pytest.MonkeyPatch) -> Iterator[str]:
    """Run a test through both implementations of rulebook_conv -- the pairs in their native form (on the
    CPU, when it builds: radet.modules.native) and in their torch form --, and through graph mode
    (radet.modules.graph_mode: the native ops' pairs where they build, and the torch form's neighbour
    tables built without host reads)."""
    monkeypatch.setattr(sparse_conv, "_TABLE_DENSITY", 0.0 if request.param == "table" else 2.0)
    torch_form = request.param in (
        "table",
        "pairs-torch",
        "graph-torch",
    )  # native pairs: "auto" takes no table
    graph = request.param.startswith("graph")
    with graph_mode(graph), use_native(False if torch_form else None):
        yield request.param


def _check_against_dense(sparse_module, grid: SparseGrid, dense_fn, out_coords_expected=None) -> None:
    """Forward and gradients (features, weight, bias) of a sparse conv (on the grid's device) vs a
    dense functional oracle on the CPU."""
    feats = grid.features.clone().requires_grad_()
    out = sparse_module(grid.replace_features(feats))
    assert out.features.device == grid.features.device
    gen = torch.Generator().manual_seed(7)
    probe = torch.randn(out.features.shape, generator=gen, dtype=out.features.dtype)
    (out.features * probe.to(out.features.device)).sum().backward()

    feats_d = grid.features.detach().cpu().clone().requires_grad_()
    weight_d = sparse_module.weight.detach().cpu().clone().requires_grad_()
    bias_d = (
        None if sparse_module.bias is None else sparse_module.bias.detach().cpu().clone().requires_grad_()
    )
    dense_out = dense_fn(on_cpu(grid, feats_d).dense(), weight_d, bias_d)
    if out_coords_expected is not None:
        assert site_set(out.coords) == out_coords_expected
    read = read_at(dense_out, out.coords.cpu())  # the dense conv evaluated at the active outputs only
    (read * probe).sum().backward()

    close = {"rtol": 1e-10, "atol": 1e-10}
    torch.testing.assert_close(out.features.cpu(), read, **close)
    torch.testing.assert_close(feats.grad.cpu(), feats_d.grad, **close)
    torch.testing.assert_close(sparse_module.weight.grad.cpu(), weight_d.grad, **close)
    if bias_d is not None:
        torch.testing.assert_close(sparse_module.bias.grad.cpu(), bias_d.grad, **close)


@pytest.mark.parametrize(
    ("kernel_size", "bias", "dilation", "stride", "density"),
    [
        (3, True, 1, 1, 0.25),
        (3, False, 1, 2, 0.08),
        (5, True, 1, 1, 0.15),
        (5, False, 1, 4, 0.5),
        (3, True, 2, 1, 0.3),
    ],
)
def test_submconv_equals_dense_conv(conv_path, kernel_size, bias, dilation, stride, density, device) -> None:
    grid = random_grid(seed=kernel_size + 10 * stride, density=density, stride=stride, device=device)
    conv = SubMConv2d(4, 5, kernel_size, bias=bias, dilation=dilation).double().to(device)
    pad = dilation * (kernel_size // 2)
    _check_against_dense(conv, grid, lambda x, w, b: F.conv2d(x, w, b, padding=pad, dilation=dilation))
    out = conv(grid)
    assert out.coords is grid.coords and out.stride == stride and out.spatial_shape == grid.spatial_shape


def test_submconv_float32_and_init() -> None:
    grid = random_grid(seed=3, dtype=torch.float32, channels=8)
    conv = SubMConv2d(8, 6)
    ref = torch.nn.Conv2d(8, 6, 3, padding=1)
    bound = 1 / math.sqrt(8 * 9)  # nn.Conv2d's: kaiming_uniform(a=sqrt(5)) and bias bound
    assert conv.weight.shape == ref.weight.shape and conv.weight.abs().max() <= bound
    assert conv.bias.abs().max() <= bound and conv.weight.std() > bound / 3
    dense = F.conv2d(grid.dense(), conv.weight, conv.bias, padding=1)
    torch.testing.assert_close(conv(grid).features, read_at(dense, grid.coords), rtol=1e-6, atol=1e-6)
    with pytest.raises(ValueError, match="channels"):
        SubMConv2d(3, 6)(grid)


def test_rulebook_shared_across_layers_and_replace_features() -> None:
    grid = random_grid(seed=5, dtype=torch.float32)
    a, b = SubMConv2d(4, 4), SubMConv2d(4, 4)
    h = a(grid)
    b(h)
    assert len(grid.cache) >= 1
    assert a.rulebook(grid) is b.rulebook(h)  # built once for the structure
    assert a.rulebook(voxel_padding(grid)) is not a.rulebook(grid)
    assert SubMConv2d(4, 4, 5).rulebook(grid) is not a.rulebook(grid)


def test_rulebook_memory_independent_of_grid_area(max_numel_mode) -> None:
    gen = torch.Generator().manual_seed(0)
    ij = torch.unique(torch.randint(0, 240, (2000, 2), generator=gen), dim=0)
    coords = torch.cat([torch.zeros(len(ij), 1, dtype=torch.int64), ij], 1)
    books, peaks = [], []
    for shape in ((240, 240), (4000, 4000)):
        with max_numel_mode() as mode:
            books.append(submanifold_rulebook(coords, shape, 3))
        peaks.append(mode.max_numel)
    sizes = [[t.numel() for t in rb.tensors()] for rb in books]
    assert sizes[0] == sizes[1]
    assert sum(sizes[0]) <= 3 * 9 * len(ij)  # O(M * K), nowhere near 240 * 240
    assert peaks[0] == peaks[1] <= 9 * len(ij)
    # same sites -> same pairs on both grids
    assert torch.equal(books[0].neighbors, books[1].neighbors)


# ------------------------------------------------------------------------------------------------
# Padding, pooling, unpooling, strided convolution


def test_voxel_padding_hand_case() -> None:
    feats = torch.tensor([[1.0, -1.0], [2.0, -2.0], [3.0, -3.0]])
    grid = SparseGrid.from_coords(
        feats, torch.tensor([[0, 0, 0], [0, 2, 2], [1, 3, 4]]), (4, 5), batch_size=2
    )
    out = voxel_padding(grid)
    b0 = {(0, i, j) for i in range(2) for j in range(2)} | {
        (0, i, j) for i in range(1, 4) for j in range(1, 4)
    }
    b1 = {(1, i, j) for i in range(2, 4) for j in range(3, 5)}
    assert set(site_set(out.coords)) == b0 | b1 and len(out.coords) == len(b0 | b1)
    assert is_sorted_by_key(out)
    values = dict(zip(site_set(out.coords), out.features.tolist(), strict=True))
    assert values[(0, 0, 0)] == [1.0, -1.0] and values[(0, 2, 2)] == [2.0, -2.0]
    assert values[(1, 3, 4)] == [3.0, -3.0] and values[(0, 1, 1)] == [0.0, 0.0]
    assert sum(abs(v[0]) for v in values.values()) == 6.0


def test_voxel_padding_random_against_dense_dilation(graph: bool, device) -> None:
    grid = random_grid(seed=11, density=0.08, device=device)
    out = voxel_padding(grid)
    occ = (on_cpu(grid, torch.ones(grid.num_sites, 1, dtype=F64)).dense() > 0).to(F64)
    expected = F.max_pool2d(occ, 3, stride=1, padding=1)[:, 0].nonzero()
    assert site_set(out.coords) == site_set(expected)  # nonzero() is (b, i, j)-lexicographic = key order
    assert out.features.device == grid.features.device
    torch.testing.assert_close(on_cpu(out).dense(), on_cpu(grid).dense(), rtol=0, atol=0)
    assert voxel_padding(grid).coords is out.coords  # structure memoised


def test_maxpool_hand_case_empty_cells_are_not_zero() -> None:
    coords = torch.tensor([[0, 0, 0], [0, 1, 1], [0, 4, 4], [0, 2, 3]])
    feats = torch.tensor([[-5.0], [-2.0], [-7.0], [4.0]])
    grid = SparseGrid.from_coords(feats, coords, (5, 5), stride=2)
    out = SparseMaxPool2d()(grid)
    assert out.spatial_shape == (3, 3) and out.stride == 4
    assert out.coords.tolist() == [[0, 0, 0], [0, 1, 1], [0, 2, 2]]
    assert out.features[:, 0].tolist() == [-2.0, 4.0, -7.0]


def test_maxpool_random_against_dense(device) -> None:
    grid = random_grid(seed=4, shape=(11, 9), density=0.3, device=device)
    feats = grid.features.clone().requires_grad_()
    out = SparseMaxPool2d()(grid.replace_features(feats))
    feats_d = grid.features.detach().cpu().clone().requires_grad_()
    dense = on_cpu(grid, feats_d).dense()
    occ = on_cpu(grid, torch.ones(grid.num_sites, 1, dtype=F64)).dense() > 0
    dense = torch.where(occ, dense, torch.full_like(dense, -math.inf))
    pooled = F.max_pool2d(dense, 2, stride=2, ceil_mode=True)
    expected_sites = torch.isfinite(pooled[:, 0]).nonzero()
    assert site_set(out.coords) == site_set(expected_sites) and out.spatial_shape == (6, 5)
    read = read_at(pooled, out.coords.cpu())
    torch.testing.assert_close(out.features.cpu(), read, rtol=0, atol=0)
    probe = torch.randn(read.shape, dtype=F64)
    (out.features * probe.to(device)).sum().backward()
    (read * probe).sum().backward()
    torch.testing.assert_close(feats.grad.cpu(), feats_d.grad)


def test_unpool_against_dense_upsampling(device) -> None:
    fine = random_grid(seed=8, shape=(11, 9), density=0.3, device=device)
    coarse = SparseMaxPool2d()(fine)
    coarse = coarse.replace_features(torch.randn(coarse.features.shape, dtype=F64).to(device))
    out = SparseUnpool()(coarse, fine)
    assert out.coords is fine.coords and out.stride == fine.stride
    up = on_cpu(coarse).dense().repeat_interleave(2, dim=2).repeat_interleave(2, dim=3)[:, :, :11, :9]
    torch.testing.assert_close(out.features.cpu(), read_at(up, fine.coords.cpu()), rtol=0, atol=0)


def test_unpool_missing_parent_gives_zeros() -> None:
    fine = SparseGrid.from_coords(torch.zeros(2, 1), torch.tensor([[0, 0, 1], [0, 3, 3]]), (4, 4))
    coarse = SparseGrid.from_coords(torch.tensor([[5.0]]), torch.tensor([[0, 1, 1]]), (2, 2), stride=2)
    assert SparseUnpool()(coarse, fine).features[:, 0].tolist() == [0.0, 5.0]
    with pytest.raises(ValueError, match="shape"):
        SparseUnpool()(coarse, SparseGrid.from_coords(torch.zeros(1, 1), torch.tensor([[0, 0, 0]]), (6, 4)))


def test_strided_conv_hand_case() -> None:
    grid = SparseGrid.from_coords(torch.ones(1, 1), torch.tensor([[0, 3, 3]]), (7, 8))
    conv3 = SparseConv2d(1, 1, kernel_size=3, stride=2, bias=False)
    out3 = conv3(grid)
    assert out3.coords.tolist() == [[0, 1, 1], [0, 1, 2], [0, 2, 1], [0, 2, 2]]
    assert out3.spatial_shape == (4, 4) and out3.stride == 2
    w = conv3.weight[0, 0]  # output (I, J) sees input (2I + u - 1, 2J + v - 1)
    assert out3.features[:, 0].tolist() == [w[2, 2].item(), w[2, 0].item(), w[0, 2].item(), w[0, 0].item()]
    out2 = SparseConv2d(1, 1, kernel_size=2, stride=2)(grid)
    assert out2.coords.tolist() == [[0, 1, 1]]


@pytest.mark.parametrize(("kernel_size", "shape"), [(3, (12, 10)), (3, (11, 9)), (2, (12, 10)), (2, (11, 9))])
def test_strided_conv_equals_dense(conv_path, kernel_size, shape, device) -> None:
    grid = random_grid(seed=kernel_size * 100 + shape[0], shape=shape, density=0.12, stride=2, device=device)
    conv = SparseConv2d(4, 3, kernel_size=kernel_size, stride=2).double().to(device)
    pad = (kernel_size - 1) // 2
    ho, wo = math.ceil(shape[0] / 2), math.ceil(shape[1] / 2)
    # zero-pad bottom/right so that the dense output has the sparse output's shape
    extra_h, extra_w = (
        (ho - 1) * 2 + kernel_size - shape[0] - 2 * pad,
        (wo - 1) * 2 + kernel_size - shape[1] - 2 * pad,
    )

    def dense_fn(x, w, b):
        return F.conv2d(F.pad(x, (0, max(extra_w, 0), 0, max(extra_h, 0))), w, b, stride=2, padding=pad)

    occ = on_cpu(grid, torch.ones(grid.num_sites, 1, dtype=F64)).dense()
    reach = dense_fn(occ, torch.ones(1, 1, kernel_size, kernel_size, dtype=F64), None)
    assert reach.shape[-2:] == (ho, wo)
    expected = site_set((reach[:, 0] > 0).nonzero())
    _check_against_dense(conv, grid, dense_fn, out_coords_expected=expected)
    out = conv(grid)
    assert out.spatial_shape == (ho, wo) and out.stride == 4 and is_sorted_by_key(out)


# ------------------------------------------------------------------------------------------------
# Per-site ops


def test_batchnorm_and_relu_on_features() -> None:
    grid = random_grid(seed=2, dtype=torch.float32)
    bn = SparseBatchNorm(4)
    out = bn(grid)
    f = grid.features
    expected = (f - f.mean(0)) / torch.sqrt(f.var(0, unbiased=False) + bn.norm.eps)
    torch.testing.assert_close(out.features, expected, rtol=1e-5, atol=1e-5)
    assert out.coords is grid.coords
    relu = SparseReLU()(grid)
    assert torch.equal(relu.features, torch.where(f > 0, f, torch.zeros_like(f)))
    empty = SparseGrid(torch.zeros(0, 4), torch.zeros(0, 3, dtype=torch.int64), (4, 4))
    assert bn(empty).num_sites == 0


def test_batchnorm_loads_the_layout_before_the_wrapper_and_converts_to_sync() -> None:
    """Old checkpoints (SparseBatchNorm was a BatchNorm1d: keys ``weight``, ...) load; Lightning's
    sync_batchnorm conversion reaches the inner BatchNorm1d, which then normalises [M, C] features."""
    grid = random_grid(seed=3, dtype=torch.float32)
    old = torch.nn.BatchNorm1d(4)
    torch.nn.init.normal_(old.weight)
    torch.nn.init.normal_(old.bias)
    old.train()(grid.features)  # running statistics
    model = torch.nn.Sequential(SparseBatchNorm(4))
    model.load_state_dict({f"0.{k}": v for k, v in old.state_dict().items()})  # the old key layout
    model.eval()
    old.eval()
    torch.testing.assert_close(model(grid).features, old(grid.features))
    synced = torch.nn.SyncBatchNorm.convert_sync_batchnorm(model)
    assert isinstance(synced[0].norm, torch.nn.SyncBatchNorm)
    torch.testing.assert_close(synced(grid).features, old(grid.features))  # eval: running statistics
    synced.train()
    out = synced(grid)  # outside a process group SyncBatchNorm normalises with the local batch
    f = grid.features
    expected = (f - f.mean(0)) / torch.sqrt(f.var(0, unbiased=False) + 1e-5) * old.weight + old.bias
    torch.testing.assert_close(out.features, expected, rtol=1e-5, atol=1e-5)


def test_empty_grid_through_every_op(graph: bool, device) -> None:
    empty = SparseGrid(
        torch.zeros(0, 4, device=device),
        torch.zeros(0, 3, dtype=torch.int64, device=device),
        (6, 6),
        batch_size=2,
    )
    assert SubMConv2d(4, 3).to(device)(empty).features.shape == (0, 3)
    assert SparseConv2d(4, 3).to(device)(empty).features.shape == (0, 3)
    assert voxel_padding(empty).num_sites == 0 and SparseMaxPool2d()(empty).num_sites == 0
    assert empty.dense().shape == (2, 4, 6, 6) and empty.dense().abs().sum() == 0


def test_pairs_conv_under_bf16_autocast_matches_float32() -> None:
    """Mixed precision: bf16 products, float32 sums; gradients reach float32 features and weights."""
    grid = random_grid(seed=21, dtype=torch.float32, channels=8)
    conv = SubMConv2d(8, 6, 5, bias=False)
    rb = conv.rulebook(grid)
    feats = grid.features.clone().requires_grad_()
    reference = sparse_conv.rulebook_conv(feats, conv.gemm_weight(), rb, algorithm="pairs")
    (reference * 2).sum().backward()
    expected_grads = feats.grad.clone(), conv.weight.grad.clone()
    feats.grad = conv.weight.grad = None
    with torch.autocast("cpu", dtype=torch.bfloat16):
        out = sparse_conv.rulebook_conv(feats, conv.gemm_weight(), rb, algorithm="pairs")
    assert out.dtype == torch.bfloat16
    (out.float() * 2).sum().backward()
    assert feats.grad.dtype == torch.float32 and conv.weight.grad.dtype == torch.float32
    torch.testing.assert_close(out.float(), reference, rtol=3e-2, atol=3e-2)
    torch.testing.assert_close(feats.grad, expected_grads[0], rtol=3e-2, atol=3e-2)
    torch.testing.assert_close(conv.weight.grad, expected_grads[1], rtol=3e-2, atol=6e-2)
