"""Per-site and structural sparse ops: batch norm, activations, voxel padding, max-pool, unpool.

Structural ops memoise the structure they derive (and its cache) on the input structure, so parallel
branches that apply the same op to the same structure get the same output structure and share its
rule books.
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

from radet.modules.graph_mode import in_graph_mode
from radet.modules.rulebook import (
    RuleBookCache,
    decode_keys,
    kernel_offsets,
    linear_keys,
    lookup_sorted,
    strided_output_shape,
    unique_valid_keys,
)
from radet.modules.sparse_grid import SparseGrid


class SparseFeatureMap(nn.Module):
    """Applies a per-row module (activation, dropout, linear...) to the features [M, C] of a grid."""

    def __init__(self, module: nn.Module) -> None:
        super().__init__()
        self.module = module

    def forward(self, grid: SparseGrid) -> SparseGrid:
        return grid.replace_features(self.module(grid.features))


class SparseReLU(SparseFeatureMap):
    """ReLU on the features of a grid."""

    def __init__(self) -> None:
        super().__init__(nn.ReLU())


def batch_norm_rows(norm: nn.Module, features: Tensor) -> Tensor:
    """``norm(features)`` for rows [R, C]; an empty [0, C] passes through (batch norm rejects it, and a
    batch without points or sites is legal: every sample of it empty). In graph mode an eval-mode batch
    norm is written out as the affine map of each row it is (``F.batch_norm`` tests its input's size,
    a data-dependent one there)."""
    if in_graph_mode() and not norm.training and getattr(norm, "running_var", None) is not None:
        scale = torch.rsqrt(norm.running_var + norm.eps)
        shift = -norm.running_mean * scale
        if norm.weight is not None:
            scale, shift = scale * norm.weight, shift * norm.weight + norm.bias
        return features * scale.to(features.dtype) + shift.to(features.dtype)
    return norm(features) if features.shape[0] > 0 else features


class SparseBatchNorm(nn.Module):
    """Batch norm over the active sites' features [M, C] (statistics over all sites of the batch).

    A wrapper around a plain ``nn.BatchNorm1d`` (``self.norm``), not a subclass: Lightning's
    ``sync_batchnorm`` (``torch.nn.SyncBatchNorm.convert_sync_batchnorm``) replaces every batch
    norm module by a ``SyncBatchNorm``, which must receive a tensor -- here the inner module, fed
    the [M, C] features. Checkpoints of the earlier layout (this module a ``BatchNorm1d`` itself,
    keys ``<name>.weight``) load unchanged: their keys are mapped to ``<name>.norm.weight``.
    """

    _KEYS = ("weight", "bias", "running_mean", "running_var", "num_batches_tracked")

    def __init__(
        self,
        num_features: int,
        eps: float = 1e-5,
        momentum: float | None = 0.1,
        affine: bool = True,
        track_running_stats: bool = True,
    ) -> None:
        super().__init__()
        self.norm = nn.BatchNorm1d(num_features, eps, momentum, affine, track_running_stats)

    @property
    def num_features(self) -> int:
        return self.norm.num_features

    def forward(self, grid: SparseGrid) -> SparseGrid:
        return grid.replace_features(batch_norm_rows(self.norm, grid.features))

    def _load_from_state_dict(self, state_dict, prefix, *args, **kwargs) -> None:  # type: ignore[override]
        for key in self._KEYS:  # the layout before the wrapper: <prefix>weight -> <prefix>norm.weight
            if prefix + key in state_dict and prefix + "norm." + key not in state_dict:
                state_dict[prefix + "norm." + key] = state_dict.pop(prefix + key)
        super()._load_from_state_dict(state_dict, prefix, *args, **kwargs)


# --------------------------------------------------------------------------------------------------
def voxel_padding(grid: SparseGrid) -> SparseGrid:
    """Adds the 8-connected empty neighbours of every active site (inside the grid), with zero features.

    Existing sites keep their features. The result is a new structure, sorted by key, on the same
    spatial shape and stride (the DPVC block's input padding).
    """

    graph = in_graph_mode()

    def build() -> tuple[Tensor, Tensor, RuleBookCache]:
        h, w = grid.spatial_shape
        off = kernel_offsets(3, 1, grid.coords.device)
        qi = grid.coords[:, 1:2] + off[:, 0]  # [M, 9]
        qj = grid.coords[:, 2:3] + off[:, 1]
        inside = (qi >= 0) & (qi < h) & (qj >= 0) & (qj < w)
        keys = (grid.coords[:, 0:1] * h + qi) * w + qj
        if graph:  # the keys outside the grid as a sentinel (no boolean compaction)
            keys, _ = unique_valid_keys(keys, inside, grid.batch_size * h * w)
        else:
            # One boolean selection of the keys, then unique: two host syncs (it was four, one a column;
            # the sentinel form saves one but sorts more).
            keys = torch.unique(keys[inside], sorted=True)
        old_to_new = lookup_sorted(keys, grid.keys())
        return decode_keys(keys, grid.spatial_shape), old_to_new, RuleBookCache()

    coords, old_to_new, cache = grid.cache.get(grid.coords, ("voxel_padding",), build)
    feats = grid.features.new_zeros((coords.shape[0], grid.num_channels)).index_add(
        0, old_to_new, grid.features
    )
    return SparseGrid(feats, coords, grid.spatial_shape, grid.stride, grid.batch_size, cache)


def parent_structure(grid: SparseGrid, factor: int) -> tuple[Tensor, Tensor, RuleBookCache]:
    """Sites of the grid ``factor`` times coarser that have children in ``grid`` (memoised).

    Returns:
        (parent coords [M_p, 3] int64 sorted by key on shape ceil(H/f) x ceil(W/f),
        child_to_parent [M] int64 row of each site's parent, the parents' cache).
    """

    def build() -> tuple[Tensor, Tensor, RuleBookCache]:
        shape = strided_output_shape(grid.spatial_shape, factor)
        c = grid.coords
        parent = torch.stack([c[:, 0], c[:, 1] // factor, c[:, 2] // factor], 1)
        keys, child_to_parent = torch.unique(linear_keys(parent, shape), sorted=True, return_inverse=True)
        return decode_keys(keys, shape), child_to_parent, RuleBookCache()

    return grid.cache.get(grid.coords, ("parents", factor), build)


class SparseMaxPool2d(nn.Module):
    """Max-pool with kernel = stride = ``kernel_size`` (default 2).

    Output sites: the unique parents (b, i // k, j // k) on shape (ceil(H/k), ceil(W/k)), stride
    ``grid.stride * k``; feature = channel-wise max over the children that exist (empty cells do not
    take part, i.e. they count as -inf, not 0).
    """

    def __init__(self, kernel_size: int = 2) -> None:
        super().__init__()
        if kernel_size < 1:
            raise ValueError(f"SparseMaxPool2d: kernel_size must be >= 1, got {kernel_size}")
        self.kernel_size = kernel_size

    def forward(self, grid: SparseGrid) -> SparseGrid:
        coords, child_to_parent, cache = parent_structure(grid, self.kernel_size)
        c = grid.num_channels
        index = child_to_parent[:, None].expand(-1, c)
        feats = grid.features.new_zeros((coords.shape[0], c)).scatter_reduce(
            0, index, grid.features, reduce="amax", include_self=False
        )
        shape = strided_output_shape(grid.spatial_shape, self.kernel_size)
        return SparseGrid(feats, coords, shape, grid.stride * self.kernel_size, grid.batch_size, cache)

    def extra_repr(self) -> str:
        return f"kernel_size={self.kernel_size}"


class SparseUnpool(nn.Module):
    """Voxel unpooling: ``forward(coarse, fine)`` gives ``fine``'s structure with, at each fine site,
    the features of its coarse parent (b, i // f, j // f), f = coarse.stride // fine.stride.

    Fine sites whose parent is not active in ``coarse`` get zeros (never the case when ``coarse``
    was pooled from ``fine``). The output shares ``fine``'s coords and cache.
    """

    def forward(self, coarse: SparseGrid, fine: SparseGrid) -> SparseGrid:
        if coarse.stride % fine.stride or coarse.batch_size != fine.batch_size:
            raise ValueError(
                f"SparseUnpool: coarse stride {coarse.stride} / batch {coarse.batch_size} does not "
                f"refine to fine stride {fine.stride} / batch {fine.batch_size}"
            )
        factor = coarse.stride // fine.stride
        if strided_output_shape(fine.spatial_shape, factor) != coarse.spatial_shape:
            raise ValueError(
                f"SparseUnpool: fine shape {fine.spatial_shape} / {factor} "
                f"!= coarse shape {coarse.spatial_shape}"
            )

        def build() -> tuple[Tensor, Tensor]:
            c = fine.coords
            parent = torch.stack([c[:, 0], c[:, 1] // factor, c[:, 2] // factor], 1)
            return coarse.coords, lookup_sorted(coarse.keys(), linear_keys(parent, coarse.spatial_shape))

        # The entry holds coarse.coords, so that id() cannot be reused by another tensor meanwhile.
        _, index = fine.cache.get(fine.coords, ("unpool", factor, id(coarse.coords)), build)
        padded = torch.cat([coarse.features, coarse.features.new_zeros((1, coarse.num_channels))])
        return fine.replace_features(padded[index])
