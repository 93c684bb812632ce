"""Rigid kernel point convolution (KPConv, Thomas et al. 2019) in 2D, re-derived in plain tensor code.

    out(q) = sum_{i in N(q)} sum_k h_ik W_k^T f_i,     h_ik = max(0, 1 - ||(p_i - q) - x_k|| / sigma)

over every support p_i within ``radius`` of the query q (the radius is the operator's reach: by
default nothing is cut; ``max_neighbors`` is an opt-in cap to the nearest ones, and a layer that
truncates says so in the log), with K fixed kernel points x_k (:func:`kernel_points`), linear
influence, no normalisation and no bias.

Two forms of the same operator:

- :class:`KPConv`, on point clouds (queries and supports anywhere, e.g. SKPBEV's raw radar points):
  the pairs of :func:`~radet.modules.neighbors.radius_pairs`, an influence per pair.
- :class:`SparseKPConv`, on a sparse grid, where queries and supports are cell centres: p_i - q is
  a lattice offset d times the cell size, so the neighbourhood is a disc of offsets
  (:func:`~radet.modules.rulebook.disc_offsets`, a rule book like a submanifold convolution's)
  and the influence depends on the offset only, a table h [O, K] computed once per (radius, cell
  size, sigma, kernel). Then

      out(q) = sum_d W'_d^T f(q + d),     W'_d = sum_k h_dk W_k,

  a sparse convolution over the disc whose O offset weights are spanned by the K kernel-point
  weights (:func:`~radet.modules.sparse_conv.rulebook_conv`), exactly the formula above: pairs x C_in x
  C_out multiply-adds. (KPConv's own order, the influence-weighted sums [M, K, C_in] first and then one
  GEMM, was a second form until 2026-12-22: on the CPU it was 1.4-2.3x slower at every layer measured,
  docs/benchmarks.md; git history keeps it.)
"""

from __future__ import annotations

import functools
import logging
import math
from typing import NamedTuple

import numpy as np
import torch
from torch import Tensor, nn

from radet.modules import native
from radet.modules.graph_mode import in_graph_mode, tracing
from radet.modules.neighbors import RadiusPairs, radius_neighbors, radius_pairs
from radet.modules.rulebook import (
    RuleBook,
    TableRuleBook,
    disc_offset_list,
    lookup_sorted,
    neighbor_table,
    offset_rulebook,
)
from radet.modules.sparse_conv import rulebook_conv, rulebook_into
from radet.modules.sparse_grid import BEVGrid, SparseGrid

__all__ = [
    "KPConv",
    "SIGMA_RADIUS_RATIO",
    "NeighborhoodCounts",
    "SparseKPConv",
    "influence_table",
    "kernel_points",
    "radius_neighbors",
    "radius_pairs",
]

log = logging.getLogger(__name__)

# Mean distance of the non-centre kernel points from the centre, as a fraction of the radius (the
# outer points sit at about 0.8 r, so that their influence still covers the rim of the disc).
_MEAN_RADIUS_RATIO = 2.0 / 3.0

#: Default influence distance sigma as a fraction of the radius: KPConv-PyTorch's standard
#: configuration, KP_extent / conv_radius = 1.2 / 2.5 (its blocks set sigma = radius * KP_extent /
#: conv_radius). The paper gives no sigma (docs/paper.md).
SIGMA_RADIUS_RATIO = 1.2 / 2.5

#: Elements of the [pairs, K, C_in] products KPConv forms at once (bounds its temporaries).
_PAIR_CHUNK = 1 << 22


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


def influence_table(offsets: Tensor, kernel: Tensor, sigma: float) -> Tensor:
    """[O, K] linear influences h = max(0, 1 - ||d - x_k|| / sigma) of 2D offsets ``d`` [O, 2]
    (metres; support - query) on kernel points ``kernel`` [K, 2] (metres), in the dtype of ``offsets``."""
    kp = kernel.to(offsets.dtype)
    # hypot of the two [O, K] differences: no [O, K, 2] temporary
    dist = torch.hypot(offsets[:, 0, None] - kp[:, 0], offsets[:, 1, None] - kp[:, 1])
    return dist.div_(-sigma).add_(1.0).clamp_min_(0.0)


class NeighborhoodCounts(NamedTuple):
    """Neighbourhood sizes of a KPConv layer's last structure (for benchmarks and logs).

    Attributes:
        used: [Q] int64 supports each query aggregated.
        within_radius: [Q] int64 supports within the radius (= ``used`` unless ``max_neighbors``
            truncated).
    """

    used: Tensor
    within_radius: Tensor

    def summary(self) -> dict[str, float]:
        """mean / max of the neighbours used and the share of truncated neighbourhoods."""
        if self.used.numel() == 0:
            return {"mean": 0.0, "max": 0.0, "mean_within_radius": 0.0, "truncated": 0.0}
        return {
            "mean": float(self.used.double().mean()),
            "max": float(self.used.max()),
            "mean_within_radius": float(self.within_radius.double().mean()),
            "truncated": float((self.within_radius > self.used).double().mean()),
        }


class KPConv(nn.Module):
    """Rigid 2D KPConv between a query and a support point set (module docstring for the formula).

    Args:
        in_channels: C_in.
        out_channels: C_out.
        radius: neighbourhood radius r (metres); also the kernel's scale.
        num_kernel_points: K.
        sigma: influence distance of a kernel point; default :data:`SIGMA_RADIUS_RATIO` * r = 0.48 r
            (the reference implementation's KP_extent / conv_radius, ``docs/paper.md``).
        max_neighbors: None (default): every support within the radius. An int: only the nearest
            ones (ties: lower support index), an opt-in speed setting; truncation is logged.
        seed: seed of the kernel point layout.

    The weight [K, C_in, C_out] is initialised like the reference implementation:
    ``kaiming_uniform_(a=sqrt(5))``, i.e. U(+-1/sqrt(C_in * C_out)) by torch's fan-in rule on a 3D tensor.
    After each forward, ``last_neighborhood`` holds the :class:`NeighborhoodCounts` it used.
    """

    def __init__(
        self,
        in_channels: int,
        out_channels: int,
        radius: float,
        num_kernel_points: int = 15,
        sigma: float | None = None,
        max_neighbors: int | None = None,
        seed: int = 0,
    ) -> None:
        super().__init__()
        if radius <= 0:
            raise ValueError(f"KPConv: radius must be > 0, got {radius}")
        if max_neighbors is not None and max_neighbors < 1:
            raise ValueError(f"KPConv: max_neighbors must be >= 1 or None, got {max_neighbors}")
        self.in_channels, self.out_channels = in_channels, out_channels
        self.radius = float(radius)
        self.sigma = float(sigma) if sigma is not None else SIGMA_RADIUS_RATIO * self.radius
        if self.sigma <= 0:
            raise ValueError(f"KPConv: sigma must be > 0, got {self.sigma}")
        self.max_neighbors = max_neighbors
        self.num_kernel_points, self.seed = num_kernel_points, seed
        self.register_buffer("kernel_points", kernel_points(num_kernel_points, self.radius, 2, seed))
        self.weight = nn.Parameter(torch.empty(num_kernel_points, in_channels, out_channels))
        nn.init.kaiming_uniform_(self.weight, a=math.sqrt(5))
        self.last_neighborhood: NeighborhoodCounts | None = None
        self._warned_truncation = False

    def _report_truncation(self, counts: NeighborhoodCounts, where: str) -> None:
        """Log (once per layer) that ``max_neighbors`` cut neighbourhoods short (a host sync, only
        when a cap is set)."""
        if self.max_neighbors is None or self._warned_truncation or tracing():  # no host read in a trace
            return
        truncated = int((counts.within_radius > counts.used).sum())
        if truncated:
            self._warned_truncation = True
            log.warning(
                "%s: max_neighbors=%d truncates %d of %d neighbourhoods within %.2f m (largest: %d); "
                "max_neighbors=null uses them whole",
                where,
                self.max_neighbors,
                truncated,
                counts.used.numel(),
                self.radius,
                int(counts.within_radius.max()),
            )

    def neighbors(
        self, query_xy: Tensor, query_batch: Tensor, support_xy: Tensor, support_batch: Tensor
    ) -> RadiusPairs:
        """The supports each query aggregates: :func:`radius_pairs`, cut to ``max_neighbors``."""
        pairs = radius_pairs(query_xy, query_batch, support_xy, support_batch, self.radius)
        if self.max_neighbors is None:
            return pairs
        keep = (pairs.rank < self.max_neighbors).nonzero().squeeze(1)
        return RadiusPairs(pairs.query[keep], pairs.support[keep], pairs.rank[keep], pairs.candidates)

    def influence(self, query_xy: Tensor, support_xy: Tensor, pairs: RadiusPairs) -> Tensor:
        """[P, K] linear influence h of each pair's support on each kernel point."""
        rel = support_xy.index_select(0, pairs.support) - query_xy.index_select(0, pairs.query)  # [P, 2]
        return influence_table(rel, self.kernel_points, self.sigma)

    def aggregate(
        self, support_features: Tensor, pairs: RadiusPairs, influence: Tensor, num_queries: int
    ) -> Tensor:
        """[Q, C_out] = sum over the pairs (q, s) of sum_k h[p, k] W_k^T f[s].

        The per-query sums sum_p h[p, k] f[s_p] ([Q, K, C_in]) are accumulated in chunks of pairs, in
        at least float32 (also under mixed precision), then one GEMM applies the weights (in autocast's
        dtype when it is on). All K kernel points take part: skipping those without influence would
        cost a host sync (``nonzero``) for terms that are zero.
        """
        accumulate = torch.promote_types(support_features.dtype, torch.float32)
        h = influence.to(accumulate)
        k, c = h.shape[1], self.in_channels
        weighted = support_features.new_zeros((num_queries, k * c), dtype=accumulate)
        step = max(1, _PAIR_CHUNK // max(k * c, 1))
        if in_graph_mode():  # one chunk: the number of pairs is data, no loop over it
            chunks = [(pairs.support, pairs.query, h)]
        else:
            chunks = (
                (pairs.support[p0 : p0 + step], pairs.query[p0 : p0 + step], h[p0 : p0 + step])
                for p0 in range(0, pairs.query.numel(), step)
            )
        for support, query, influence_chunk in chunks:
            gathered = support_features.index_select(0, support).to(accumulate)
            term = (influence_chunk[:, :, None] * gathered[:, None, :]).reshape(-1, k * c)
            weighted = weighted.index_add(0, query, term)
        return weighted.to(support_features.dtype) @ self.weight.reshape(k * c, self.out_channels)

    def forward(
        self,
        query_xy: Tensor,
        query_batch: Tensor,
        support_xy: Tensor,
        support_batch: Tensor,
        support_features: Tensor,
        neighbors: RadiusPairs | None = None,
    ) -> Tensor:
        """KPConv of ``support_features`` [S, C_in] at the queries.

        Args:
            query_xy: [Q, 2] float; query_batch: [Q] int.
            support_xy: [S, 2] float; support_batch: [S] int.
            support_features: [S, C_in].
            neighbors: optional precomputed pairs from :meth:`neighbors`.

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
            # the pairs kept per query: all within the radius, or the nearest max_neighbors of them
            cap = self.max_neighbors
            used = neighbors.candidates if cap is None else neighbors.candidates.clamp(max=cap)
        else:
            used = torch.zeros(query_xy.shape[0], dtype=torch.int64, device=query_xy.device)
            used.index_add_(0, neighbors.query, torch.ones_like(neighbors.query))
        counts = NeighborhoodCounts(used, neighbors.candidates)
        self.last_neighborhood = None if tracing() else counts  # no traced tensors kept
        self._report_truncation(counts, f"KPConv(r={self.radius:g} m)")
        with torch.no_grad():  # positions are not learned: no graph through the geometry
            h = self.influence(query_xy, support_xy, neighbors)
        return self.aggregate(support_features, neighbors, h, query_xy.shape[0])

    def extra_repr(self) -> str:
        return (
            f"{self.in_channels}, {self.out_channels}, radius={self.radius}, sigma={self.sigma}, "
            f"K={self.num_kernel_points}, max_neighbors={self.max_neighbors}"
        )


class SparseKPConv(KPConv):
    """KPConv over a sparse grid: queries = supports = the active cells' centres (metres).

    ``forward(grid, geometry)`` maps features [M, C_in] -> [M, C_out] on the same structure, as a
    sparse convolution over the disc of lattice offsets within the radius at the grid's cell size
    (module docstring). ``forward(grid, geometry, into=padded)`` evaluates it at the sites of
    ``padded`` (a superset of ``grid``'s, same grid) reading only ``grid``'s sites: equal to
    ``forward(padded)`` when ``padded`` holds zeros at its other sites, and cheaper.

    The rule book depends only on the structures, the radius, the cell size and ``max_neighbors``:
    it is memoised in the grid's cache and shared by every layer with the same settings. Offsets
    whose influence on every kernel point is zero are left out of it (their terms are zero). The
    influence table is computed in float64 from the ``kernel_points`` buffer, once per cell size, and
    kept in the weight's dtype.

    The offset weights W'_d = sum_k h_dk W_k are formed in the weight's dtype (float32 under mixed
    precision: autocast is off for that product), and the convolution over the disc is
    :func:`~radet.modules.sparse_conv.rulebook_conv` (products in autocast's dtype, sums in float32). Its
    backward keeps the features and W' only.
    """

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        # A host copy of the kernel points (made here and at load_state_dict, never in a forward): the
        # influence tables are host work, and reading the buffer back from a GPU would be a sync.
        self._host_kernel = self.kernel_points.detach().double().numpy().copy()
        self._tables: dict[tuple, tuple[list[int], Tensor]] = {}

    def influences(
        self, spacing: float, device: torch.device, dtype: torch.dtype
    ) -> tuple[list[int], Tensor]:
        """(rows of the disc offsets with any influence, their [O', K] influence table on ``device``).

        Memoised per layer (no host-device copy per forward) and per ``kernel_points`` tensor (moving the
        module makes a new one); loading a state dict clears it. In-place writes to the buffer do not
        (DDP broadcasts the buffers, the same values, before every forward: each would cost a host
        sync); change the kernel points through ``load_state_dict``. In an export trace made afresh
        (constants of the traced graph, never kept beyond it).
        """
        traced = tracing()
        key = (spacing, device, dtype, None if traced else self.kernel_points.data_ptr())
        if traced or key not in self._tables:
            # Host work in numpy (float64): constants of the layer, not device reads (but the kernel points)
            offsets = np.asarray(disc_offset_list(self.radius, spacing), dtype=np.float64) * spacing
            kernel_xy = self._host_kernel
            distance = np.hypot(offsets[:, 0, None] - kernel_xy[:, 0], offsets[:, 1, None] - kernel_xy[:, 1])
            table = np.clip(1.0 - distance / self.sigma, 0.0, None)  # influence_table's h
            rows = np.flatnonzero(table.sum(1) > 0).tolist()
            built = (rows, torch.from_numpy(table[rows]).to(device=device, dtype=dtype))
            if traced:
                return built
            self._tables[key] = built
        return self._tables[key]

    def _load_from_state_dict(self, *args, **kwargs) -> None:  # type: ignore[override]
        self._tables.clear()  # the kernel points may change
        super()._load_from_state_dict(*args, **kwargs)
        self._host_kernel = self.kernel_points.detach().cpu().double().numpy().copy()

    def rulebook(
        self, grid: SparseGrid, geometry: BEVGrid, into: SparseGrid | None = None
    ) -> tuple[RuleBook | TableRuleBook, NeighborhoodCounts | None]:
        """(rule book over the offsets with influence, neighbourhood counts over the whole disc); in graph
        mode (:meth:`graph_rulebook`) no counts (None)."""
        target = grid if into is None else into
        spacing = geometry.cell_size * grid.stride
        rows, _ = self.influences(spacing, grid.features.device, self.weight.dtype)
        if in_graph_mode():
            return self.graph_rulebook(grid, target, spacing, rows), None

        def build() -> tuple[RuleBook, NeighborhoodCounts]:
            # A cap ranks the neighbours among all of ``into``'s sites (the zeros included): then the
            # pairs are chosen there and restricted to ``grid``'s sites afterwards, the same result
            # as the capped KPConv on the padded grid.
            rank_in_target = self.max_neighbors is not None and target.coords is not grid.coords
            source = target if rank_in_target else grid
            full = offset_rulebook(
                source.coords,
                target.coords,
                grid.spatial_shape,
                disc_offset_list(self.radius, spacing),
                identity=source.coords is target.coords,
                max_per_output=self.max_neighbors,
            )
            used = full.pairs_per_output()
            if rank_in_target:
                full = full.restrict_inputs(lookup_sorted(grid.keys(), target.keys()), grid.num_sites)
            counts = NeighborhoodCounts(used, used if full.candidates is None else full.candidates)
            return full.select_offsets(rows), counts

        key = ("kpconv", self.radius, spacing, self.max_neighbors, tuple(rows))
        return rulebook_into(grid, target, key, build)

    def graph_rulebook(
        self, grid: SparseGrid, target: SparseGrid, spacing: float, rows: list[int]
    ) -> RuleBook | TableRuleBook:
        """Graph mode's rule book of the offsets with influence (no host read): the native op's pairs where it
        runs (:func:`~radet.modules.native.rulebook_native`), else the neighbour table
        (:func:`~radet.modules.rulebook.neighbor_table`). No neighbourhood counts: they are the eager
        forms' report (``last_neighborhood``), and a cap, which they would report, is refused here."""
        if self.max_neighbors is not None:
            raise ValueError(
                f"SparseKPConv(r={self.radius:g} m): graph mode (export) needs max_neighbors=null, got "
                f"{self.max_neighbors}"
            )
        disc = disc_offset_list(self.radius, spacing)
        offsets = tuple(disc[row] for row in rows)
        same = grid.coords is target.coords
        pairs = native.rulebook_native(grid.coords, target.coords)
        builder = offset_rulebook if pairs else neighbor_table

        def build() -> RuleBook | TableRuleBook:
            return builder(grid.coords, target.coords, grid.spatial_shape, offsets, identity=same)

        return rulebook_into(grid, target, ("kpconv-graph", pairs, self.radius, spacing, tuple(rows)), build)

    def macs(self, grid: SparseGrid, geometry: BEVGrid, into: SparseGrid | None = None) -> int:
        """Multiply-adds of a call on these structures: pairs x C_in x C_out over the disc, plus forming
        W'_d = sum_k h_dk W_k (O' x K x C_in x C_out)."""
        rulebook, _ = self.rulebook(grid, geometry, into)
        c_in, c_out = self.in_channels, self.out_channels
        return (rulebook.num_pairs + rulebook.kernel_volume * self.num_kernel_points) * c_in * c_out

    def forward(  # type: ignore[override]
        self, grid: SparseGrid, geometry: BEVGrid, into: SparseGrid | None = None
    ) -> SparseGrid:
        if grid.num_channels != self.in_channels:
            raise ValueError(f"SparseKPConv: expected {self.in_channels} channels, got {grid.num_channels}")
        target = grid if into is None else into
        spacing = geometry.cell_size * grid.stride
        rulebook, counts = self.rulebook(grid, geometry, into)
        self.last_neighborhood = None if tracing() else counts  # no traced tensors kept
        if counts is not None:
            self._report_truncation(counts, f"SparseKPConv(r={self.radius:g} m, cells of {spacing:g} m)")
        rows, h = self.influences(spacing, grid.features.device, self.weight.dtype)
        with torch.autocast(grid.features.device.type, enabled=False):  # W' in the weight's dtype
            weight = (h @ self.weight.reshape(self.num_kernel_points, -1)).view(
                len(rows), self.in_channels, self.out_channels
            )
        return target.replace_features(rulebook_conv(grid.features, weight, rulebook))
