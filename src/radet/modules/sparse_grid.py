"""BEV grid geometry and the sparse grid tensor type (:class:`SparseGrid`).

Frame: the reference ego frame of a sample (x forward, y left), metres. Cell (i, j) of the base grid
covers x in [x_min + i * s, x_min + (i + 1) * s) and y in [y_min + j * s, y_min + (j + 1) * s); at
stride k the cell size is ``s * k``. Index i runs along x (the H axis), j along y (the W axis).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

import torch
from torch import Tensor

from radet.modules.graph_mode import check, true_if_known
from radet.modules.rulebook import RuleBookCache, decode_keys, linear_keys, unique_valid_keys


@dataclass(frozen=True)
class BEVGrid:
    """Geometry of the base BEV grid (metres, reference ego frame)."""

    x_min: float = -60.0
    x_max: float = 60.0
    y_min: float = -60.0
    y_max: float = 60.0
    cell_size: float = 0.5

    def __post_init__(self) -> None:
        if self.cell_size <= 0:
            raise ValueError(f"BEVGrid.cell_size must be > 0, got {self.cell_size}")
        for lo, hi, name in ((self.x_min, self.x_max, "x"), (self.y_min, self.y_max, "y")):
            n = (hi - lo) / self.cell_size
            if n < 1 or abs(n - round(n)) > 1e-6:
                raise ValueError(
                    f"BEVGrid: {name} range [{lo}, {hi}) is not a positive whole number of "
                    f"cells of {self.cell_size} m"
                )

    def shape(self, stride: int = 1) -> tuple[int, int]:
        """(H, W) at ``stride``: ceil(base size / stride), as repeated 2x downsampling gives."""
        h = round((self.x_max - self.x_min) / self.cell_size)
        w = round((self.y_max - self.y_min) / self.cell_size)
        return (math.ceil(h / stride), math.ceil(w / stride))

    def in_range(self, xy: Tensor) -> Tensor:
        """[N] bool: x in [x_min, x_max) and y in [y_min, y_max) (NaN is out of range). xy: [N, 2] m."""
        x, y = xy[:, 0], xy[:, 1]
        return (x >= self.x_min) & (x < self.x_max) & (y >= self.y_min) & (y < self.y_max)

    def cell_of(self, xy: Tensor, stride: int = 1) -> Tensor:
        """[N, 2] int64 (i, j) of the cells containing ``xy`` [N, 2] (metres) at ``stride``.

        Clamped into the grid: only meaningful where :meth:`in_range` holds (the clamp absorbs
        float rounding of points just below x_max / y_max).
        """
        s = self.cell_size * stride
        h, w = self.shape(stride)
        i = torch.floor((xy[:, 0] - self.x_min) / s).long().clamp(0, h - 1)
        j = torch.floor((xy[:, 1] - self.y_min) / s).long().clamp(0, w - 1)
        return torch.stack([i, j], dim=1)

    def cell_centres(self, ij: Tensor, stride: int = 1, dtype: torch.dtype = torch.float32) -> Tensor:
        """[M, 2] metres (x, y) of the centres of cells ``ij`` [M, 2] int (i, j) at ``stride``."""
        s = self.cell_size * stride
        centres = (ij.to(dtype) + 0.5) * s  # the origin added as scalars: no upload to the device
        return torch.stack([centres[:, 0] + self.x_min, centres[:, 1] + self.y_min], dim=1)


class PointAssignment(NamedTuple):
    """Result of :meth:`SparseGrid.from_points`.

    Attributes:
        grid: the structure; features [M, 0].
        point_to_cell: [N] int64 row of each point's cell in ``grid``, -1 for points out of range.
        in_range: [N] bool, the points that were assigned.
    """

    grid: SparseGrid
    point_to_cell: Tensor
    in_range: Tensor


@dataclass(eq=False)
class SparseGrid:
    """A batch of sparse 2D feature maps: the active sites and their features.

    Attributes:
        features: [M, C] float, one row per active site.
        coords: [M, 3] int64 (batch, i, j). Invariant: rows sorted by strictly increasing linear key
            ``b * H * W + i * W + j`` (unique sites, deterministic order); every op keeps it, and
            neighbour look-ups rely on it.
        spatial_shape: (H, W) of this grid (H along x / i, W along y / j).
        stride: cell size relative to the base grid (cell size = base cell size * stride).
        batch_size: B; batch indices are in [0, B).
        cache: rule books and derived structures of ``coords``; shared by every grid made with
            :meth:`replace_features`, so layers on the same structure build them once.
    """

    features: Tensor
    coords: Tensor
    spatial_shape: tuple[int, int]
    stride: int = 1
    batch_size: int = 1
    cache: RuleBookCache = field(default_factory=RuleBookCache, repr=False)

    def __post_init__(self) -> None:
        self.spatial_shape = (int(self.spatial_shape[0]), int(self.spatial_shape[1]))
        if self.coords.dim() != 2 or self.coords.shape[1] != 3 or self.coords.dtype != torch.int64:
            raise ValueError(
                f"SparseGrid.coords must be [M, 3] int64, got {tuple(self.coords.shape)} {self.coords.dtype}"
            )
        if self.features.dim() != 2 or true_if_known(self.features.shape[0] != self.coords.shape[0]):
            raise ValueError(
                f"SparseGrid.features must be [M, C] with M = {self.coords.shape[0]} sites, "
                f"got {tuple(self.features.shape)}"
            )
        if self.stride < 1 or self.batch_size < 1 or min(self.spatial_shape) < 1:
            raise ValueError(
                f"SparseGrid: bad stride {self.stride}, batch_size {self.batch_size} "
                f"or spatial_shape {self.spatial_shape}"
            )

    # ----------------------------------------------------------------------------------------------
    @classmethod
    def from_points(
        cls, xy: Tensor, batch_index: Tensor, grid: BEVGrid, batch_size: int, stride: int = 1
    ) -> PointAssignment:
        """Active sites of the cells that contain points.

        Args:
            xy: [N, 2] float, metres in the reference ego frame.
            batch_index: [N] int, sample of each point, in [0, batch_size).
            grid: base grid geometry.
            batch_size: B.
            stride: build the structure on the grid of this stride.
        """
        if xy.dim() != 2 or xy.shape[1] != 2 or batch_index.shape != xy.shape[:1]:
            raise ValueError(
                f"from_points: xy must be [N, 2] and batch_index [N], got {tuple(xy.shape)} "
                f"and {tuple(batch_index.shape)}"
            )
        batch_index = batch_index.long()
        outside = ((batch_index < 0) | (batch_index >= batch_size)).any()
        check(~outside, f"from_points: batch_index outside [0, {batch_size})")
        shape = grid.shape(stride)
        mask = grid.in_range(xy)
        # Points out of range take a sentinel key: one unique over all points, no boolean compaction (one
        # host sync, not three).
        keys = linear_keys(torch.cat([batch_index[:, None], grid.cell_of(xy, stride)], dim=1), shape)
        keys, cell = unique_valid_keys(keys, mask, batch_size * shape[0] * shape[1])
        point_to_cell = torch.where(mask, cell, -1)
        structure = cls(
            features=xy.new_zeros((keys.numel(), 0)),
            coords=decode_keys(keys, shape),
            spatial_shape=shape,
            stride=stride,
            batch_size=batch_size,
        )
        return PointAssignment(structure, point_to_cell, mask)

    @classmethod
    def from_coords(
        cls,
        features: Tensor,
        coords: Tensor,
        spatial_shape: tuple[int, int],
        stride: int = 1,
        batch_size: int = 1,
    ) -> SparseGrid:
        """Grid from unsorted (features [M, C], coords [M, 3]); raises on duplicate or out-of-grid sites."""
        coords = coords.long()
        h, w = spatial_shape
        bad = (coords[:, 0] < 0) | (coords[:, 0] >= batch_size) | (coords[:, 1] < 0) | (coords[:, 1] >= h)
        bad |= (coords[:, 2] < 0) | (coords[:, 2] >= w)
        if bool(bad.any()):
            raise ValueError(
                f"from_coords: site {coords[bad][0].tolist()} outside batch/grid {spatial_shape}"
            )
        keys = linear_keys(coords, spatial_shape)
        order = torch.argsort(keys)
        if bool((keys[order][1:] == keys[order][:-1]).any()):
            raise ValueError("from_coords: duplicate sites")
        return cls(features[order], coords[order], spatial_shape, stride, batch_size)

    # ----------------------------------------------------------------------------------------------
    @property
    def num_sites(self) -> int:
        return self.coords.shape[0]

    @property
    def num_channels(self) -> int:
        return self.features.shape[1]

    def keys(self) -> Tensor:
        """[M] int64 linear keys (memoised)."""
        return self.cache.get(self.coords, ("keys",), lambda: linear_keys(self.coords, self.spatial_shape))

    def replace_features(self, features: Tensor) -> SparseGrid:
        """Same structure (same coords object and rule-book cache), new features [M, C']."""
        return SparseGrid(features, self.coords, self.spatial_shape, self.stride, self.batch_size, self.cache)

    @classmethod
    def from_dense(cls, dense: Tensor, stride: int = 1) -> SparseGrid:
        """Every cell of a dense map [B, C, H, W] as a site: a *full* grid (rows in key order: batch,
        i, j), so the sparse heads read every cell of a dense backbone's map (differentiable)."""
        if dense.dim() != 4:
            raise ValueError(f"SparseGrid.from_dense needs [B, C, H, W], got {tuple(dense.shape)}")
        b, c, h, w = dense.shape
        axes = [torch.arange(n, device=dense.device) for n in (b, h, w)]
        coords = torch.stack(torch.meshgrid(*axes, indexing="ij"), dim=-1).reshape(-1, 3)
        return cls(dense.permute(0, 2, 3, 1).reshape(-1, c), coords, (h, w), stride, b)

    @property
    def is_full(self) -> bool:
        """Whether every cell of the grid is a site (the sites are unique, so the count tells)."""
        # a data-dependent number of sites (graph mode) is not taken to fill the grid: no guard on it
        return true_if_known(
            self.num_sites == self.batch_size * self.spatial_shape[0] * self.spatial_shape[1]
        )

    def dense(self) -> Tensor:
        """[B, C, H, W] dense copy, zeros at empty sites (for tests and plots; differentiable)."""
        if self.is_full:  # rows are in key order: a view
            h, w = self.spatial_shape
            return self.features.reshape(self.batch_size, h, w, -1).permute(0, 3, 1, 2)
        h, w = self.spatial_shape
        out = self.features.new_zeros((self.batch_size * h * w, self.num_channels))
        out = out.index_add(0, linear_keys(self.coords, self.spatial_shape), self.features)
        return out.view(self.batch_size, h, w, -1).permute(0, 3, 1, 2)
