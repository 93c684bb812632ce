"""KPConv and the radius neighbour search against brute-force python loops."""

from __future__ import annotations

import math

import pytest
import torch

from radet.modules.kpconv import KPConv, SparseKPConv, kernel_points, radius_neighbors
from radet.modules.sparse import BEVGrid, SparseGrid, voxel_padding

F64 = torch.float64


def brute_neighbors(q_xy, q_b, s_xy, s_b, radius, max_nb) -> list[list[int]]:
    """For each query: supports of its batch within radius (inclusive), nearest first, ties by index."""
    q_xy, q_b, s_xy, s_b = q_xy.tolist(), q_b.tolist(), s_xy.tolist(), s_b.tolist()
    result = []
    for (qx, qy), qb in zip(q_xy, q_b, strict=True):
        cands = []
        for s, ((sx, sy), sb) in enumerate(zip(s_xy, s_b, strict=True)):
            d2 = (sx - qx) * (sx - qx) + (sy - qy) * (sy - qy)
            if sb == qb and d2 <= radius * radius:
                cands.append((d2, s))
        chosen = [s for _, s in sorted(cands)[:max_nb]]
        result.append(chosen + [len(s_xy)] * (max_nb - len(chosen)))
    return result


def brute_kpconv(q_xy, q_b, s_xy, s_b, feats, weight, kp, radius, sigma, max_nb) -> torch.Tensor:
    """out(q) = sum over the nearest max_nb supports within r of sum_k h_ik W_k^T f_i (plain loops)."""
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


def test_radius_neighbors_equals_brute_force() -> None:
    q_xy, q_b, s_xy, s_b = random_clouds(0, 60, 200, batch_size=3, extent=8.0)
    r = 1.5
    # exactly at the radius (exact in binary), and a query with nobody around
    s_xy[0] = torch.tensor([103.5, 3.0], dtype=F64)
    q_xy[0] = torch.tensor([102.0, 3.0], dtype=F64)
    s_b[0], q_b[0] = 1, 1
    q_xy[1] = torch.tensor([-500.0, -500.0], dtype=F64)
    for max_nb in (4, 64):
        got = radius_neighbors(q_xy, q_b, s_xy, s_b, r, max_nb)
        assert got.dtype == torch.int64 and got.shape == (60, max_nb)
        expected = brute_neighbors(q_xy, q_b, s_xy, s_b, r, max_nb)
        assert got.tolist() == expected
    assert 0 in got[0].tolist()  # the point at exactly r counts
    assert got[1].tolist() == [200] * 64
    assert max(sum(s < 200 for s in row) for row in expected) > 4  # truncation was exercised


def test_radius_neighbors_no_cross_batch_and_empty_sets() -> None:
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
        radius_neighbors(xy, batch, xy, batch, 2.0, 16)
    assert mode.max_numel <= 20 * n  # never anything like n * n = 4e8


def test_kpconv_equals_brute_force_and_gradients() -> None:
    q_xy, q_b, s_xy, s_b = random_clouds(1, 14, 40, batch_size=2, extent=3.0)
    r, max_nb = 1.25, 6
    s_xy[0], q_xy[0], s_b[0], q_b[0] = (
        torch.tensor([1.25, 0.5], dtype=F64),
        torch.tensor([0.0, 0.5], dtype=F64),
        0,
        0,
    )
    q_xy[1] = torch.tensor([50.0, 50.0], dtype=F64)  # no neighbours
    conv = KPConv(3, 4, radius=r, sigma=0.6 * r, max_neighbors=max_nb).double()
    feats = torch.randn(40, 3, dtype=F64, requires_grad=True)
    out = conv(q_xy, q_b, s_xy, s_b, feats)
    weight_o = conv.weight.detach().clone().requires_grad_()
    feats_o = feats.detach().clone().requires_grad_()
    expected = brute_kpconv(q_xy, q_b, s_xy, s_b, feats_o, weight_o, conv.kernel_points, r, 0.6 * r, max_nb)
    torch.testing.assert_close(out, expected, rtol=1e-10, atol=1e-10)
    assert out[1].abs().max() == 0 and out.abs().sum(1).gt(0).sum() >= 10
    nbrs = brute_neighbors(q_xy, q_b, s_xy, s_b, r, 10**6)
    assert max(sum(s < 40 for s in row) for row in nbrs) > max_nb  # truncation exercised
    assert 0 in nbrs[0]  # the support at exactly r is a neighbour
    probe = torch.randn(out.shape, dtype=F64)
    (out * probe).sum().backward()
    (expected * probe).sum().backward()
    torch.testing.assert_close(feats.grad, feats_o.grad, rtol=1e-10, atol=1e-10)
    torch.testing.assert_close(conv.weight.grad, weight_o.grad, rtol=1e-10, atol=1e-10)
    assert conv.weight.grad.abs().sum() > 0


def test_kpconv_init_and_defaults() -> None:
    conv = KPConv(32, 64, radius=3.75)
    assert conv.weight.shape == (15, 32, 64) and conv.sigma == pytest.approx(1.5)
    assert conv.weight.abs().max() <= 1 / math.sqrt(32 * 64)  # kaiming_uniform(a=sqrt(5)), fan_in = 32*64
    assert conv.max_neighbors == 32 and conv.kernel_points.norm(dim=1).max() <= 3.75


def test_sparse_kpconv_on_cell_centres() -> None:
    geometry = BEVGrid(x_min=-5, x_max=5, y_min=-3, y_max=4, cell_size=0.5)
    gen = torch.Generator().manual_seed(3)
    h, w = geometry.shape(2)
    occ = torch.rand(2, h, w, generator=gen) < 0.3
    coords = occ.nonzero()
    grid = SparseGrid(torch.randn(len(coords), 3, generator=gen, dtype=F64), coords, (h, w), 2, 2)
    r = 2.25
    conv = SparseKPConv(3, 5, radius=r, max_neighbors=7).double()
    out = conv(grid, geometry)
    assert out.coords is grid.coords and out.features.shape == (len(coords), 5)
    # cell centres at stride 2 (1 m cells): x = -5 + (i + 0.5) * 1
    xy = torch.stack([-5 + (coords[:, 1] + 0.5), -3 + (coords[:, 2] + 0.5)], 1).to(F64)
    b = coords[:, 0]
    expected = brute_kpconv(
        xy, b, xy, b, grid.features, conv.weight.detach(), conv.kernel_points, r, 0.4 * r, 7
    )
    torch.testing.assert_close(out.features, expected, rtol=1e-10, atol=1e-10)
    # a second layer on the same (or a replaced-features) structure reuses the neighbour table
    n_cached = len(grid.cache)
    SparseKPConv(5, 5, radius=r, max_neighbors=7).double()(out, geometry)
    assert len(grid.cache) == n_cached
    padded = voxel_padding(grid)
    SparseKPConv(3, 5, radius=r, max_neighbors=7).double()(padded, geometry)
    assert len(padded.cache) >= 1 and padded.cache is not grid.cache
