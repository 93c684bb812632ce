"""Rigid kernel point convolution (KPConv, Thomas et al. 2019) in 2D, re-derived in plain tensor code.

    out(q) = sum_{i in N(q)} sum_k h_ik W_k^T f_i,     h_ik = max(0, 1 - ||(p_i - q) - x_k|| / sigma)

over the supports p_i within ``radius`` of the query q (at most ``max_neighbors`` nearest), with
K fixed kernel points x_k (:func:`kernel_points`), linear influence, no normalisation and no bias.
"""

from __future__ import annotations

import functools
import math

import torch
from torch import Tensor, nn

from radet.modules.neighbors import radius_neighbors
from radet.modules.sparse_grid import BEVGrid, SparseGrid

__all__ = ["KPConv", "SparseKPConv", "kernel_points", "radius_neighbors"]

# Mean distance of the non-centre kernel points from the centre, as a fraction of the radius
# (the convention of the reference implementation: the outer points sit at about 0.8 r, so their
# influence, sigma ~ 0.4 r, still covers the rim of the disc).
_MEAN_RADIUS_RATIO = 2.0 / 3.0


@functools.lru_cache(maxsize=32)
def _unit_kernel_points(num_points: int, dimension: int, seed: int) -> Tensor:
    """[num_points, dimension] float64 kernel points with unit radius (see :func:`kernel_points`)."""
    gen = torch.Generator().manual_seed(seed)
    n = num_points - 1
    # Uniform start in the unit ball (random direction, radius ~ U^(1/d)).
    x = torch.randn(n, dimension, generator=gen, dtype=torch.float64)
    x = x / x.norm(dim=1, keepdim=True).clamp_min(1e-12)
    x = x * torch.rand(n, 1, generator=gen, dtype=torch.float64) ** (1.0 / dimension)
    pts = torch.cat([torch.zeros(1, dimension, dtype=torch.float64), x])
    eye = torch.eye(num_points, dtype=torch.bool)
    # Energy E = sum_{i<j} 1 / ||x_i - x_j|| + c / 2 * sum_i ||x_i||^2 with c chosen so that the
    # equilibrium has about unit extent; the centre point is fixed. Gradient descent with a
    # shrinking, per-point clipped step.
    c = float(num_points)
    steps = 3000
    for it in range(steps):
        diff = pts[:, None, :] - pts[None, :, :]  # [K, K, D], x_i - x_j
        dist = diff.norm(dim=-1).masked_fill(eye, 1.0)
        repulsion = -(diff / dist[..., None] ** 3).masked_fill(eye[..., None], 0.0).sum(1)  # dE/dx_i
        grad = repulsion + c * pts
        grad[0] = 0.0
        step = 0.05 * (1.0 - it / steps) + 1e-4
        move = grad * (step / grad.norm(dim=1, keepdim=True).clamp_min(1e-12)).clamp(max=0.1)
        pts = pts - move
    radii = pts[1:].norm(dim=1)
    pts = pts * (_MEAN_RADIUS_RATIO / radii.mean())
    # Inside the unit disc whatever the configuration (a no-op for the usual K).
    return pts / pts.norm(dim=1).max().clamp_min(1.0)


def kernel_points(
    num_points: int = 15,
    radius: float = 1.0,
    dimension: int = 2,
    seed: int = 0,
    dtype: torch.dtype = torch.float32,
) -> Tensor:
    """Rigid KPConv kernel points: one at the centre, the others spread by repulsion inside the disc.

    The free points minimise a Coulomb repulsion (between all points, centre included) plus a
    harmonic attraction to the centre, from a seeded random start; the result is scaled so that
    their mean distance from the centre is 2/3 of ``radius``, and all lie within ``radius``.
    Deterministic for a given (num_points, dimension, seed), computed once and cached.

    Returns:
        [num_points, dimension] tensor (metres when ``radius`` is), row 0 = the origin.
    """
    if num_points < 1 or dimension < 1:
        raise ValueError(
            f"kernel_points: need num_points >= 1 and dimension >= 1, got {num_points}, {dimension}"
        )
    if num_points == 1:
        return torch.zeros(1, dimension, dtype=dtype)
    return (_unit_kernel_points(num_points, dimension, seed) * radius).to(dtype)


class KPConv(nn.Module):
    """Rigid 2D KPConv between a query and a support point set (module docstring for the formula).

    Args:
        in_channels: C_in.
        out_channels: C_out.
        radius: neighbourhood radius r (metres); also the kernel's scale.
        num_kernel_points: K.
        sigma: influence distance of a kernel point; default 0.4 * r (the ratio DESIGN.md takes
            from the reference implementation).
        max_neighbors: neighbours kept per query (the nearest ones).
        seed: seed of the kernel point layout.

    The weight [K, C_in, C_out] is initialised like the reference implementation:
    ``kaiming_uniform_(a=sqrt(5))``, i.e. U(+-1/sqrt(C_in * C_out)) by torch's fan-in rule on a 3D tensor.
    """

    def __init__(
        self,
        in_channels: int,
        out_channels: int,
        radius: float,
        num_kernel_points: int = 15,
        sigma: float | None = None,
        max_neighbors: int = 32,
        seed: int = 0,
    ) -> None:
        super().__init__()
        if radius <= 0:
            raise ValueError(f"KPConv: radius must be > 0, got {radius}")
        self.in_channels, self.out_channels = in_channels, out_channels
        self.radius = float(radius)
        self.sigma = float(sigma) if sigma is not None else 0.4 * self.radius
        self.max_neighbors = max_neighbors
        self.num_kernel_points, self.seed = num_kernel_points, seed
        self.register_buffer("kernel_points", kernel_points(num_kernel_points, self.radius, 2, seed))
        self.weight = nn.Parameter(torch.empty(num_kernel_points, in_channels, out_channels))
        nn.init.kaiming_uniform_(self.weight, a=math.sqrt(5))

    def neighbors(
        self, query_xy: Tensor, query_batch: Tensor, support_xy: Tensor, support_batch: Tensor
    ) -> Tensor:
        """[Q, max_neighbors] int64 neighbour table, shadow = S (:func:`radius_neighbors`)."""
        return radius_neighbors(
            query_xy, query_batch, support_xy, support_batch, self.radius, self.max_neighbors
        )

    def influence(self, query_xy: Tensor, support_xy: Tensor, neighbors: Tensor) -> Tensor:
        """[Q, max_neighbors, K] linear influence h of each neighbour on each kernel point (0: shadow)."""
        n_s = support_xy.shape[0]
        if n_s == 0:
            return query_xy.new_zeros((*neighbors.shape, self.num_kernel_points))
        rel = support_xy[neighbors.clamp(max=n_s - 1)] - query_xy[:, None, :]  # [Q, N, 2]
        kp = self.kernel_points.to(rel.dtype)
        # hypot of the two [Q, N, K] differences: no [Q, N, K, 2] temporary
        dist = torch.hypot(rel[..., 0, None] - kp[:, 0], rel[..., 1, None] - kp[:, 1])
        h = dist.div_(-self.sigma).add_(1.0).clamp_min_(0.0)
        return h.mul_((neighbors < n_s)[..., None])

    def aggregate(
        self,
        support_features: Tensor,
        neighbors: Tensor,
        influence: Tensor,
        kernel_index: Tensor | None = None,
    ) -> Tensor:
        """[Q, C_out] = sum_n sum_k h[q, n, k] W_k^T f[neighbors[q, n]].

        ``kernel_index`` [K'] (optional): the kernel points that ``influence`` [Q, N, K'] holds (the
        others have no influence anywhere, so their terms are zero).
        """
        padded = torch.cat([support_features, support_features.new_zeros((1, self.in_channels))])  # shadow
        gathered = padded[neighbors]  # [Q, N, C_in]
        weighted = influence.transpose(1, 2) @ gathered  # [Q, K', C_in]
        weight = self.weight if kernel_index is None else self.weight.index_select(0, kernel_index)
        flat = weighted.reshape(-1, weight.shape[0] * self.in_channels)
        return flat @ weight.reshape(-1, self.out_channels)

    def forward(
        self,
        query_xy: Tensor,
        query_batch: Tensor,
        support_xy: Tensor,
        support_batch: Tensor,
        support_features: Tensor,
        neighbors: Tensor | None = None,
    ) -> Tensor:
        """KPConv of ``support_features`` [S, C_in] at the queries.

        Args:
            query_xy: [Q, 2] float; query_batch: [Q] int.
            support_xy: [S, 2] float; support_batch: [S] int.
            support_features: [S, C_in].
            neighbors: optional precomputed [Q, max_neighbors] table from :meth:`neighbors`.

        Returns:
            [Q, C_out]; zero for a query without neighbours.
        """
        if support_features.shape != (support_xy.shape[0], self.in_channels):
            raise ValueError(
                f"KPConv: support_features must be [{support_xy.shape[0]}, {self.in_channels}], "
                f"got {tuple(support_features.shape)}"
            )
        if neighbors is None:
            neighbors = self.neighbors(query_xy, query_batch, support_xy, support_batch)
        with torch.no_grad():  # positions are not learned: no graph through the geometry
            h = self.influence(query_xy, support_xy, neighbors).to(support_features.dtype)
        return self.aggregate(support_features, neighbors, h)

    def extra_repr(self) -> str:
        return (
            f"{self.in_channels}, {self.out_channels}, radius={self.radius}, sigma={self.sigma}, "
            f"K={self.num_kernel_points}, max_neighbors={self.max_neighbors}"
        )


class SparseKPConv(KPConv):
    """KPConv over a sparse grid: queries = supports = the active cells' centres (metres).

    ``forward(grid, geometry)`` maps features [M, C_in] -> [M, C_out] on the same structure. The
    neighbour table and the influences depend only on the structure and the kernel, so they are
    memoised in the grid's cache and shared by every layer with the same settings.
    """

    def forward(self, grid: SparseGrid, geometry: BEVGrid) -> SparseGrid:  # type: ignore[override]
        if grid.num_channels != self.in_channels:
            raise ValueError(f"SparseKPConv: expected {self.in_channels} channels, got {grid.num_channels}")
        dtype = grid.features.dtype
        key = (
            "kpconv",
            geometry,
            self.radius,
            self.max_neighbors,
            self.sigma,
            self.num_kernel_points,
            self.seed,
            dtype,
        )

        def build() -> tuple[Tensor, Tensor, Tensor | None]:
            xy = geometry.cell_centres(grid.coords[:, 1:], grid.stride, dtype=dtype)
            batch = grid.coords[:, 0]
            nbr = self.neighbors(xy, batch, xy, batch)
            h = self.influence(xy, xy, nbr)
            if nbr.shape[0] == 0:
                return nbr, h, None
            # Drop what only adds zeros: neighbour columns that are shadow in every row (rows are
            # padded at the end) and kernel points without influence (at strides whose cells are
            # farther apart than the radius only the centre point remains).
            columns = max(int((nbr < nbr.shape[0]).sum(1).max()), 1)
            kernel_index = (h > 0).flatten(0, 1).any(0).nonzero().squeeze(1)
            return nbr[:, :columns].contiguous(), h[:, :columns, kernel_index].contiguous(), kernel_index

        neighbors, h, kernel_index = grid.cache.get(grid.coords, key, build)
        return grid.replace_features(self.aggregate(grid.features, neighbors, h, kernel_index))
