"""Rule books: which input site feeds which output site through which kernel offset.

A site is addressed by its linearised key ``b * H * W + i * W + j`` (int64). Site lists are kept
sorted by key, so a neighbour look-up is a ``torch.searchsorted`` over the active sites: memory and
time are proportional to the number of active sites times the kernel area, never to ``H * W``.

A rule book is built once per structure and kernel shape and memoised in a :class:`RuleBookCache`
that every :class:`~radet.modules.sparse_grid.SparseGrid` sharing the same ``coords`` tensor shares.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, TypeVar

import torch
from torch import Tensor

T = TypeVar("T")


def linear_keys(coords: Tensor, spatial_shape: tuple[int, int]) -> Tensor:
    """Linearised site keys.

    Args:
        coords: [M, 3] int64 (batch, i, j).
        spatial_shape: (H, W) of the grid the coordinates live on.

    Returns:
        [M] int64, ``b * H * W + i * W + j``.
    """
    h, w = spatial_shape
    return (coords[:, 0] * h + coords[:, 1]) * w + coords[:, 2]


def decode_keys(keys: Tensor, spatial_shape: tuple[int, int]) -> Tensor:
    """Inverse of :func:`linear_keys`: [M] int64 keys -> [M, 3] int64 (batch, i, j)."""
    h, w = spatial_shape
    j = keys % w
    rest = keys // w
    return torch.stack([rest // h, rest % h, j], dim=1)


def lookup_sorted(sorted_keys: Tensor, query_keys: Tensor, valid: Tensor | None = None) -> Tensor:
    """Positions of ``query_keys`` in ``sorted_keys``; ``len(sorted_keys)`` (the shadow) where absent.

    Args:
        sorted_keys: [M] int64, strictly increasing.
        query_keys: any shape, int64.
        valid: optional bool mask of ``query_keys``' shape; invalid queries map to the shadow
            (used for offsets that fall outside the grid and would otherwise alias another row).

    Returns:
        int64 tensor of ``query_keys``' shape with values in [0, M].
    """
    m = sorted_keys.numel()
    if m == 0:
        return torch.full_like(query_keys, 0)
    pos = torch.searchsorted(sorted_keys, query_keys)
    pos_c = pos.clamp(max=m - 1)
    found = sorted_keys[pos_c] == query_keys
    if valid is not None:
        found &= valid
    return torch.where(found, pos_c, torch.full_like(pos_c, m))


class RuleBookCache:
    """Memo of everything derived from one site structure (rule books, keys, coarser structures).

    It is bound to one ``coords`` tensor (by identity): asked with another tensor it starts afresh,
    so a stale entry can never be served for a different structure.
    """

    def __init__(self) -> None:
        self._owner: Tensor | None = None
        self._entries: dict[Any, Any] = {}

    def get(self, coords: Tensor, key: Any, build: Callable[[], T]) -> T:
        """The entry for ``key`` on the structure ``coords``, built by ``build()`` on first use."""
        if self._owner is not coords:
            self._owner = coords
            self._entries = {}
        if key not in self._entries:
            with torch.no_grad():
                self._entries[key] = build()
        return self._entries[key]

    def __contains__(self, key: Any) -> bool:
        return key in self._entries

    def __len__(self) -> int:
        return len(self._entries)


@dataclass(frozen=True, eq=False)
class RuleBook:
    """Input/output site pairs of a sparse convolution, for each of its K kernel offsets.

    Offsets are numbered ``k = u * kernel_size + v`` with (u, v) the row/column of the kernel, i.e.
    the same order as a ``torch.nn.Conv2d`` weight ``[out, in, k, k]`` flattened over its last two dims.

    Attributes:
        neighbors: [M_out, K] int64; input site feeding output site o through offset k, or
            ``num_inputs`` (a shadow row with zero features) where there is none.
        in_index: [P] int64 input site of each active pair, pairs grouped by offset.
        out_index: [P] int64 output site of each active pair.
        counts: number of pairs of each offset (python ints, K of them): offset k owns the slice
            ``sum(counts[:k]) : sum(counts[:k + 1])`` of ``in_index`` / ``out_index``.
        num_inputs: M_in.
        identity_offset: an offset whose pairs are exactly (m, m) for every site, or None (the
            centre of a submanifold kernel: it needs no gather or scatter).
    """

    neighbors: Tensor
    in_index: Tensor
    out_index: Tensor
    counts: tuple[int, ...]
    num_inputs: int
    identity_offset: int | None = None

    @property
    def num_outputs(self) -> int:
        return self.neighbors.shape[0]

    @property
    def kernel_volume(self) -> int:
        return self.neighbors.shape[1]

    @property
    def num_pairs(self) -> int:
        return self.in_index.numel()

    def pairs(self, k: int) -> tuple[Tensor, Tensor]:
        """(in_index, out_index) of offset ``k``: two [P_k] int64 tensors."""
        start = sum(self.counts[:k])
        stop = start + self.counts[k]
        return self.in_index[start:stop], self.out_index[start:stop]

    def tensors(self) -> list[Tensor]:
        """Every tensor the rule book holds (for memory accounting)."""
        return [self.neighbors, self.in_index, self.out_index]

    @staticmethod
    def from_neighbors(neighbors: Tensor, num_inputs: int, identity_offset: int | None = None) -> RuleBook:
        """Rule book from a [M_out, K] neighbour table whose shadow value is ``num_inputs``."""
        valid_t = (neighbors < num_inputs).t()  # [K, M_out]; nonzero() is row-major -> grouped by k
        k_idx, out_index = valid_t.nonzero(as_tuple=True)
        in_index = neighbors[out_index, k_idx]
        counts = torch.bincount(k_idx, minlength=neighbors.shape[1]).tolist()
        return RuleBook(neighbors, in_index, out_index, tuple(counts), num_inputs, identity_offset)


def kernel_offsets(kernel_size: int, dilation: int = 1, device: torch.device | None = None) -> Tensor:
    """[K, 2] int64 (du, dv) offsets of a centred kernel, ``k = u * kernel_size + v``."""
    r = kernel_size // 2
    steps = (torch.arange(kernel_size, device=device) - r) * dilation
    du, dv = torch.meshgrid(steps, steps, indexing="ij")
    return torch.stack([du.reshape(-1), dv.reshape(-1)], dim=1)


def submanifold_rulebook(
    coords: Tensor, spatial_shape: tuple[int, int], kernel_size: int, dilation: int = 1
) -> RuleBook:
    """Rule book of a submanifold convolution: outputs = inputs, offsets centred on each site.

    Matches ``F.conv2d(dense, w, padding=dilation * (kernel_size // 2), dilation=dilation)`` read at
    the active sites.

    Args:
        coords: [M, 3] int64 (batch, i, j), sorted by linear key.
        spatial_shape: (H, W).
        kernel_size: odd kernel size.
        dilation: kernel dilation.
    """
    if kernel_size % 2 != 1:
        raise ValueError(f"submanifold convolution needs an odd kernel_size, got {kernel_size}")
    h, w = spatial_shape
    keys = linear_keys(coords, spatial_shape)
    off = kernel_offsets(kernel_size, dilation, coords.device)  # [K, 2]
    qi = coords[:, 1:2] + off[:, 0]  # [M, K]
    qj = coords[:, 2:3] + off[:, 1]
    inside = (qi >= 0) & (qi < h) & (qj >= 0) & (qj < w)
    qkeys = (coords[:, 0:1] * h + qi) * w + qj
    neighbors = lookup_sorted(keys, qkeys, inside)
    return RuleBook.from_neighbors(neighbors, coords.shape[0], identity_offset=off.shape[0] // 2)


def strided_output_shape(spatial_shape: tuple[int, int], stride: int) -> tuple[int, int]:
    """(ceil(H / stride), ceil(W / stride)): the shape of a grid downsampled by ``stride``."""
    return (math.ceil(spatial_shape[0] / stride), math.ceil(spatial_shape[1] / stride))


def strided_rulebook(
    coords: Tensor, spatial_shape: tuple[int, int], kernel_size: int, stride: int
) -> tuple[Tensor, RuleBook]:
    """Rule book of a regular (not submanifold) strided sparse convolution.

    Output site (I, J) reads input (I * stride + u - p, J * stride + v - p) through offset (u, v),
    with p = (kernel_size - 1) // 2; the outputs are the sites whose receptive field holds an active
    input. Output grid: ``strided_output_shape(spatial_shape, stride)``. The dense equivalent is
    ``F.conv2d(x, w, stride=stride, padding=p)`` on the grid zero-padded at its bottom/right border up
    to the size that yields that output shape.

    Args:
        coords: [M, 3] int64 (batch, i, j), sorted by linear key.
        spatial_shape: (H, W) of the input grid.

    Returns:
        (out_coords [M_out, 3] int64 sorted by key on the output grid, rule book).
    """
    out_shape = strided_output_shape(spatial_shape, stride)
    pad = (kernel_size - 1) // 2
    m = coords.shape[0]
    off = kernel_offsets(kernel_size, 1, coords.device) + kernel_size // 2  # (u, v) in [0, k)
    ni = coords[:, 1:2] + pad - off[:, 0]  # [M, K] = I * stride where an output exists
    nj = coords[:, 2:3] + pad - off[:, 1]
    ok = (ni % stride == 0) & (nj % stride == 0)
    oi, oj = ni.div(stride, rounding_mode="floor"), nj.div(stride, rounding_mode="floor")
    ok &= (oi >= 0) & (oi < out_shape[0]) & (oj >= 0) & (oj < out_shape[1])
    in_idx, k_idx = ok.nonzero(as_tuple=True)
    cand_keys = (coords[in_idx, 0] * out_shape[0] + oi[in_idx, k_idx]) * out_shape[1] + oj[in_idx, k_idx]
    out_keys, out_idx = torch.unique(cand_keys, sorted=True, return_inverse=True)
    neighbors = torch.full((out_keys.numel(), off.shape[0]), m, dtype=torch.int64, device=coords.device)
    neighbors[out_idx, k_idx] = in_idx  # one input per (output, offset): the map is injective
    return decode_keys(out_keys, out_shape), RuleBook.from_neighbors(neighbors, m)
