"""Rule books: which input site feeds which output site through which kernel offset.

A site is addressed by its linearised key ``b * H * W + i * W + j`` (int64). Site lists are kept
sorted by key, so a neighbour look-up is a ``torch.searchsorted`` over the active sites: memory and
time are proportional to the number of active sites times the kernel area, never to ``H * W``.

A rule book is built once per structure and kernel shape and memoised in a :class:`RuleBookCache`
that every :class:`~radet.modules.sparse_grid.SparseGrid` sharing the same ``coords`` tensor shares.
"""

from __future__ import annotations

import functools
import itertools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, TypeVar

import torch
from torch import Tensor

from radet.modules import native
from radet.modules.graph_mode import constant_cache, tracing

T = TypeVar("T")


def _counts_field(counts: Tensor) -> tuple[int, ...] | Tensor:
    """A rule book's ``counts`` from a [K] int64 tensor: host ints, or while tracing the tensor itself (its
    values are data there: the graph passes it on to the native convolution, unread)."""
    return counts if tracing() else tuple(counts.tolist())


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
    # a sentinel above every key at position m: no clamp, and no branch on m (0 sites included)
    extended = torch.cat([sorted_keys, sorted_keys.new_full((1,), torch.iinfo(sorted_keys.dtype).max)])
    pos = torch.searchsorted(sorted_keys, query_keys)
    found = extended[pos] == query_keys
    if valid is not None:
        found &= valid
    return torch.where(found, pos, m)


def unique_valid_keys(keys: Tensor, valid: Tensor, sentinel: int) -> tuple[Tensor, Tensor]:
    """(sorted unique keys of the valid entries [U], the row of each entry of ``keys`` among them [keys'
    shape], U for the invalid ones), by one ``unique`` without boolean compaction: the invalid entries
    take the ``sentinel`` key (above every valid key), which is appended once so that it is always there,
    and is the last unique key (dropped). One data-dependent size (U) instead of two."""
    flat = torch.cat([torch.where(valid, keys, sentinel).reshape(-1), keys.new_full((1,), sentinel)])
    unique, inverse = torch.unique(flat, sorted=True, return_inverse=True)
    return unique[:-1], inverse[:-1].view_as(keys)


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

    For the square kernels of :func:`submanifold_rulebook` and :func:`strided_rulebook` offsets are
    numbered ``k = u * kernel_size + v`` with (u, v) the row/column of the kernel, i.e. the same order
    as a ``torch.nn.Conv2d`` weight ``[out, in, k, k]`` flattened over its last two dims; for
    :func:`offset_rulebook` they are the rows of the offsets it was given.

    Attributes:
        in_index: [P] int64 input site of each active pair, pairs grouped by offset.
        out_index: [P] int64 output site of each active pair.
        counts: number of pairs of each offset (python ints, K of them): offset k owns the slice
            ``sum(counts[:k]) : sum(counts[:k + 1])`` of ``in_index`` / ``out_index``. While tracing
            (``torch.export``) a native rule book holds them as the native op's [K] int64 tensor instead
            (the values are data there); the methods that slice by them then refuse
            (:meth:`host_counts`), the native convolution takes the tensor (:meth:`count_tensor`).
        num_inputs: M_in.
        num_outputs: M_out.
        identity_offset: an offset whose pairs are exactly (m, m) for every site, or None (the
            centre of a submanifold kernel: it needs no gather or scatter).
        candidates: [M_out] int64 inputs inside each output's kernel footprint before a
            ``max_per_output`` cap (:func:`offset_rulebook`), or None when nothing was capped.
    """

    in_index: Tensor
    out_index: Tensor
    counts: tuple[int, ...] | Tensor
    num_inputs: int
    num_outputs: int
    identity_offset: int | None = None
    candidates: Tensor | None = None
    _table: list[Tensor] = field(default_factory=list, repr=False)
    _count_tensor: list[Tensor] = field(default_factory=list, repr=False)

    @property
    def kernel_volume(self) -> int:
        return len(self.counts)

    @property
    def num_pairs(self) -> int:
        return self.in_index.numel()

    def host_counts(self) -> tuple[int, ...]:
        """``counts`` as Python ints; a traced rule book's are data (ValueError naming the way out)."""
        if isinstance(self.counts, Tensor):
            raise ValueError(
                "this rule book's pair counts are traced data (torch.export with the native ops): only the "
                "native convolution takes it; RADET_NATIVE=0 exports the torch forms instead"
            )
        return self.counts

    def count_tensor(self) -> Tensor:
        """``counts`` as a [K] int64 CPU tensor (what the native convolution takes), made once per rule book
        (every layer sharing it passes the same tensor)."""
        if isinstance(self.counts, Tensor):
            return self.counts
        if not self._count_tensor:
            self._count_tensor.append(torch.tensor(self.counts, dtype=torch.int64))
        return self._count_tensor[0]

    @property
    def neighbors(self) -> Tensor:
        """[M_out, K] int64: the input site feeding output o through offset k, or ``num_inputs``
        (a shadow row with zero features) where there is none. Built from the pairs on first use."""
        if not self._table:
            table = torch.full(
                (self.num_outputs, self.kernel_volume),
                self.num_inputs,
                dtype=torch.int64,
                device=self.in_index.device,
            )
            start = 0  # offset by offset: the pairs' offsets are known from ``counts`` (no upload)
            for k, n in enumerate(self.host_counts()):
                if n:
                    table[self.out_index[start : start + n], k] = self.in_index[start : start + n]
                start += n
            self._table.append(table)
        return self._table[0]

    def pairs(self, k: int) -> tuple[Tensor, Tensor]:
        """(in_index, out_index) of offset ``k``: two [P_k] int64 tensors."""
        counts = self.host_counts()
        start = sum(counts[:k])
        stop = start + counts[k]
        return self.in_index[start:stop], self.out_index[start:stop]

    def pair_offsets(self) -> Tensor:
        """[P] int64 offset of each pair (from ``counts``: one upload of their running sums, a search)."""
        device = self.in_index.device
        ends = torch.tensor(list(itertools.accumulate(self.host_counts())), dtype=torch.int64, device=device)
        return segment_ids(ends, self.num_pairs)

    def pairs_per_output(self) -> Tensor:
        """[M_out] int64 number of pairs (inputs used) of each output site."""
        return counts_of(self.out_index, self.num_outputs)

    def select_offsets(self, keep: list[int]) -> RuleBook:
        """The rule book of the offsets ``keep`` only (in that order; e.g. those with a non-zero weight)."""
        if keep == list(range(self.kernel_volume)):
            return self
        counts = self.host_counts()
        starts = [0]
        for n in counts:
            starts.append(starts[-1] + n)
        slices = [slice(starts[k], starts[k + 1]) for k in keep]
        empty = self.in_index[:0]
        in_index = torch.cat([self.in_index[s] for s in slices]) if slices else empty
        out_index = torch.cat([self.out_index[s] for s in slices]) if slices else empty
        identity = keep.index(self.identity_offset) if self.identity_offset in keep else None
        return RuleBook(
            in_index,
            out_index,
            tuple(counts[k] for k in keep),
            self.num_inputs,
            self.num_outputs,
            identity,
            self.candidates,
        )

    def restrict_inputs(self, mapping: Tensor, num_inputs: int) -> RuleBook:
        """The pairs whose input is in a subset of the inputs, re-indexed into that subset.

        Args:
            mapping: [M_in] int64, the new index of every input, or >= ``num_inputs`` for the
                inputs to drop (e.g. :func:`lookup_sorted` of the subset's keys).
            num_inputs: size of the subset.
        """
        new_in = mapping.index_select(0, self.in_index)
        keep = (new_in < num_inputs).nonzero().squeeze(1)
        counts = counts_of(self.pair_offsets().index_select(0, keep), self.kernel_volume).tolist()
        return RuleBook(
            new_in.index_select(0, keep),
            self.out_index.index_select(0, keep),
            tuple(counts),
            num_inputs,
            self.num_outputs,
            None,
            self.candidates,
        )

    def tensors(self) -> list[Tensor]:
        """Every tensor the rule book holds (for memory accounting)."""
        extra = [self.candidates] if self.candidates is not None else []
        return [self.in_index, self.out_index, *extra, *self._table]

    @staticmethod
    def from_neighbors(neighbors: Tensor, num_inputs: int, identity_offset: int | None = None) -> RuleBook:
        """Rule book from a [M_out, K] neighbour table whose shadow value is ``num_inputs``."""
        valid_t = (neighbors < num_inputs).t()  # [K, M_out]; nonzero() is row-major -> grouped by k
        k_idx, out_index = valid_t.nonzero(as_tuple=True)
        in_index = neighbors[out_index, k_idx]
        return RuleBook(
            in_index,
            out_index,
            _counts_field(counts_of(k_idx, neighbors.shape[1])),
            num_inputs,
            neighbors.shape[0],
            identity_offset,
            None,
            [neighbors],
        )


@dataclass(frozen=True, eq=False)
class TableRuleBook:
    """A rule book held as its neighbour table only: the form of graph mode (:mod:`radet.modules.graph_mode`).

    No pair list and no per-offset counts (sizes the host would have to read): a convolution over it is
    one gather of ``neighbors`` and one GEMM (:func:`~radet.modules.sparse_conv.rulebook_conv`'s "table"
    algorithm), the same sums as over the pairs of the :class:`RuleBook` of the same offsets.

    Attributes:
        neighbors: [M_out, K] int64, the input feeding output o through offset k, or ``num_inputs``
            (the shadow row) where there is none.
        num_inputs: M_in.
        identity_offset: as :class:`RuleBook`'s.
    """

    neighbors: Tensor
    num_inputs: int
    identity_offset: int | None = None

    @property
    def num_outputs(self) -> int:
        return self.neighbors.shape[0]

    @property
    def kernel_volume(self) -> int:
        return self.neighbors.shape[1]

    def pairs_per_output(self) -> Tensor:
        """[M_out] int64 number of inputs of each output site."""
        return (self.neighbors < self.num_inputs).sum(1)

    def select_offsets(self, keep: list[int]) -> TableRuleBook:
        """The table of the offsets ``keep`` only, in that order."""
        if keep == list(range(self.kernel_volume)):
            return self
        identity = keep.index(self.identity_offset) if self.identity_offset in keep else None
        index = torch.tensor(keep, dtype=torch.int64, device=self.neighbors.device)
        return TableRuleBook(self.neighbors.index_select(1, index), self.num_inputs, identity)

    def tensors(self) -> list[Tensor]:
        return [self.neighbors]


def neighbor_table(
    in_coords: Tensor,
    out_coords: Tensor,
    spatial_shape: tuple[int, int],
    offsets: Offsets,
    identity: bool = False,
) -> TableRuleBook:
    """The :class:`TableRuleBook` of "output o reads input o + d_k" (:func:`offset_rulebook`'s pairs as
    a table), with no host read: one ``searchsorted`` per output site and offset of the shifted keys,
    bounds checked per offset (a shift out of the grid must not wrap into another row or sample).

    Args:
        in_coords: [M_in, 3] int64 sorted by key; out_coords: [M_out, 3] int64 sorted by key.
        spatial_shape: (H, W).
        offsets: K (di, dj) Python ints.
        identity: as :func:`offset_rulebook`'s.
    """
    h, w = spatial_shape
    m_in = in_coords.shape[0]
    plan = _offset_plan(offsets)
    delta = _plan_tensors(offsets, out_coords.device)["offsets"]  # [K, 2]
    in_keys = linear_keys(in_coords, spatial_shape)
    qi = out_coords[:, 1:2] + delta[:, 0]  # [M_out, K]
    qj = out_coords[:, 2:3] + delta[:, 1]
    inside = (qi >= 0) & (qi < h) & (qj >= 0) & (qj < w)
    query = (out_coords[:, 0:1] * h + qi) * w + qj
    table = lookup_sorted(in_keys, query.contiguous(), valid=inside)  # M_in (the shadow) where absent
    return TableRuleBook(table, m_in, plan.centre if identity else None)


def _strided_candidates(
    coords: Tensor, out_shape: tuple[int, int], kernel_size: int, stride: int
) -> tuple[Tensor, Tensor]:
    """(ok [M, K] bool, key [M, K] int64): whether input m reaches an output of the strided grid through
    offset k, and that output's linear key on ``out_shape`` (meaningful where ok)."""
    pad = (kernel_size - 1) // 2
    off = kernel_offsets(kernel_size, 1, coords.device) + kernel_size // 2  # (u, v) in [0, k)
    ni = coords[:, 1:2] + pad - off[:, 0]  # [M, K] = I * stride where an output exists
    nj = coords[:, 2:3] + pad - off[:, 1]
    ok = (ni % stride == 0) & (nj % stride == 0)
    oi, oj = ni.div(stride, rounding_mode="floor"), nj.div(stride, rounding_mode="floor")
    ok &= (oi >= 0) & (oi < out_shape[0]) & (oj >= 0) & (oj < out_shape[1])
    return ok, (coords[:, 0:1] * out_shape[0] + oi) * out_shape[1] + oj


def strided_table(
    coords: Tensor, spatial_shape: tuple[int, int], kernel_size: int, stride: int, batch_size: int
) -> tuple[Tensor, TableRuleBook]:
    """:func:`strided_rulebook` in graph mode: the same output sites and the same neighbour table, the
    candidate outputs out of the grid mapped to a sentinel key (one ``unique``, no boolean compaction)."""
    out_shape = strided_output_shape(spatial_shape, stride)
    m, volume = coords.shape[0], kernel_size * kernel_size
    ok, cand = _strided_candidates(coords, out_shape, kernel_size, stride)
    keys, output = unique_valid_keys(cand, ok, batch_size * out_shape[0] * out_shape[1])
    # Row U (past the outputs) takes every invalid candidate (each writes the shadow value) and is dropped;
    # every other (output, offset) slot has exactly one input (the map is injective).
    neighbors = torch.full(((keys.shape[0] + 1) * volume,), m, dtype=torch.int64, device=coords.device)
    slot = output * volume + torch.arange(volume, device=coords.device)
    rows = torch.arange(m, device=coords.device)[:, None].expand(m, volume)
    neighbors.index_put_((slot.reshape(-1),), torch.where(ok, rows, m).reshape(-1))
    return decode_keys(keys, out_shape), TableRuleBook(neighbors.view(-1, volume)[:-1], m)


def counts_of(index: Tensor, size: int) -> Tensor:
    """[size] int64 occurrences of each value of ``index`` (int64, values in [0, size)): ``bincount``
    without its read-back of the input's range on CUDA."""
    return torch.zeros(size, dtype=torch.int64, device=index.device).index_add_(
        0, index, torch.ones_like(index)
    )


@constant_cache(maxsize=32)
def kernel_offsets(kernel_size: int, dilation: int = 1, device: torch.device | None = None) -> Tensor:
    """[K, 2] int64 (du, dv) offsets of a centred kernel, ``k = u * kernel_size + v``
    (:func:`kernel_offset_list` on ``device``; memoised per device: read it, do not modify it)."""
    return torch.tensor(kernel_offset_list(kernel_size, dilation), dtype=torch.int64).view(-1, 2).to(device)


def segment_ids(ends: Tensor, total: int) -> Tensor:
    """[total] int64: for each position 0..total-1, the segment holding it, the segments being the runs
    that end (exclusive) at ``ends`` (int64 running sums). ``repeat_interleave`` of the segment lengths
    without its read-back of them on CUDA."""
    return torch.searchsorted(ends, torch.arange(total, device=ends.device), right=True)


@functools.lru_cache(maxsize=64)
def disc_offset_list(radius: float, cell_size: float) -> tuple[tuple[int, int], ...]:
    """:func:`disc_offsets` as Python ints (host constants, memoised): no tensor op, no device."""
    if radius <= 0 or cell_size <= 0:
        raise ValueError(f"disc_offsets: need radius > 0 and cell_size > 0, got {radius}, {cell_size}")
    n = int(math.floor(radius / cell_size)) + 1
    inside = [
        (di, dj)
        for di in range(-n, n + 1)
        for dj in range(-n, n + 1)
        if (di * cell_size) ** 2 + (dj * cell_size) ** 2 <= radius * radius
    ]
    return tuple(sorted(inside, key=lambda d: (d[0] * d[0] + d[1] * d[1], d[0], d[1])))


def disc_offsets(radius: float, cell_size: float, device: torch.device | None = None) -> Tensor:
    """The lattice offsets of a disc: every (di, dj) with ``(di * s)^2 + (dj * s)^2 <= radius^2``.

    Distances are those between cell centres, ``||(di, dj)|| * cell_size`` (metres), compared in
    float64, the rim included. Ordered by distance, ties by (di, dj) lexicographically, which for a
    fixed output site is the order of the input sites' keys (so "nearest first, ties by lower
    input index", as :func:`~radet.modules.neighbors.radius_neighbors` orders point neighbours).

    Args:
        radius: disc radius (metres), > 0.
        cell_size: lattice spacing (metres), > 0.

    Returns:
        [O, 2] int64, row 0 = (0, 0).
    """
    return (
        torch.tensor(disc_offset_list(float(radius), float(cell_size)), dtype=torch.int64)
        .view(-1, 2)
        .to(device)
    )


@functools.lru_cache(maxsize=16)
def kernel_offset_list(kernel_size: int, dilation: int = 1) -> tuple[tuple[int, int], ...]:
    """:func:`kernel_offsets` as Python ints (host constants, memoised)."""
    r = kernel_size // 2
    steps = [(u - r) * dilation for u in range(kernel_size)]
    return tuple((du, dv) for du in steps for dv in steps)


#: Elements of the [offsets x sites] look-up done at once by :func:`offset_rulebook` (bounds its
#: temporaries at a few hundred MB however many sites a batch holds).
_LOOKUP_CHUNK = 1 << 23


Offsets = tuple[tuple[int, int], ...]


@dataclass(frozen=True)
class _OffsetPlan:
    """What :func:`offset_rulebook` needs of an offset set, worked out on the host once (memoised).

    Attributes:
        centre: the row of (0, 0), or None.
        intervals: (di, first dj, last dj) per kernel row if every row di is a contiguous run of dj (a
            disc, a square kernel), else None.
        low: (min di, min dj). width: of the offsets' bounding box.
        slot: the row of each bounding-box cell ``(di - low_i) * width + dj - low_j``, -1 for none.
    """

    centre: int | None
    intervals: tuple[tuple[int, int, int], ...] | None
    low: tuple[int, int]
    width: int
    slot: tuple[int, ...]


@functools.lru_cache(maxsize=128)
def _offset_plan(offsets: Offsets) -> _OffsetPlan:
    if len(set(offsets)) != len(offsets):
        raise ValueError("offset_rulebook: offsets must be distinct")
    centre = offsets.index((0, 0)) if (0, 0) in offsets else None
    rows: dict[int, list[int]] = {}
    for di, dj in offsets:
        rows.setdefault(di, []).append(dj)
    runs = tuple((di, min(c), max(c)) for di, c in sorted(rows.items()))
    contiguous = all(hi - lo + 1 == len(rows[di]) for di, lo, hi in runs)
    low = (min(d[0] for d in offsets), min(d[1] for d in offsets))
    height = max(d[0] for d in offsets) - low[0] + 1
    width = max(d[1] for d in offsets) - low[1] + 1
    slot = [-1] * (height * width)
    for k, (di, dj) in enumerate(offsets):
        slot[(di - low[0]) * width + dj - low[1]] = k
    return _OffsetPlan(centre, runs if contiguous else None, low, width, tuple(slot))


@constant_cache(maxsize=256)
def _plan_tensors(offsets: Offsets, device: torch.device) -> dict[str, Tensor]:
    """The plan's tensors on ``device``, memoised: made on the host and copied once (constants)."""
    plan = _offset_plan(offsets)
    out = {
        "offsets": torch.tensor(offsets, dtype=torch.int64).view(-1, 2),
        "slot": torch.tensor(plan.slot, dtype=torch.int64),
    }
    if plan.intervals is not None:
        out["intervals"] = torch.tensor(plan.intervals, dtype=torch.int64).view(-1, 3)
    return {name: t.to(device) for name, t in out.items()}


def _as_offsets(offsets: Tensor | Sequence[Sequence[int]]) -> Offsets:
    """Offsets as a hashable tuple of (di, dj) ints (a tensor is read back: pass Python ints to avoid it)."""
    if isinstance(offsets, Tensor):
        if offsets.dim() != 2 or offsets.shape[1] != 2:
            raise ValueError(f"offset_rulebook: offsets must be [K, 2], got {tuple(offsets.shape)}")
        offsets = offsets.tolist()
    return tuple((int(di), int(dj)) for di, dj in offsets)


def _interval_pairs(
    base_coords: Tensor,
    target_coords: Tensor,
    target_keys: Tensor,
    spatial_shape: tuple[int, int],
    rows: Tensor,
    first: Tensor,
    last: Tensor,
) -> tuple[Tensor, Tensor, Tensor]:
    """All (base, target) pairs with target - base in the offset set given by row intervals.

    For each base site and each kernel row di, the targets of row i + di with j + first <= j' <=
    j + last form one run of the sorted keys: two ``torch.searchsorted`` per (site, row) give it
    (2 R look-ups a site instead of one per offset), and the runs expand into pairs. Rows and columns
    are bounded explicitly, so no shift wraps into another row or sample.

    Returns:
        (base index [P], target index [P], (di, dj) = target - base [P, 2]) ordered by kernel row,
        then base site.
    """
    h, w = spatial_shape
    b, i, j = base_coords[:, 0], base_coords[:, 1], base_coords[:, 2]
    qi = i[None, :] + rows[:, None]  # [R, M]
    row_key = (b[None, :] * h + qi) * w
    start = (j[None, :] + first[:, None]).clamp(0, w)
    stop = (j[None, :] + last[:, None] + 1).clamp(0, w)
    lo = torch.searchsorted(target_keys, row_key + start)
    count = torch.searchsorted(target_keys, row_key + stop) - lo
    count = count.masked_fill_((qi < 0) | (qi >= h) | (stop <= start), 0).view(-1)
    ends = torch.cumsum(count, 0)
    total = int(ends[-1]) if ends.numel() else 0  # the one read-back: the number of pairs
    device = base_coords.device
    # each pair's (site, row) segment by a search of the running ends (repeat_interleave reads back)
    segment = segment_ids(ends, total)
    first_of_segment = (ends - count).index_select(0, segment)
    target = torch.arange(total, device=device) - first_of_segment + lo.view(-1).index_select(0, segment)
    row_id = segment.div(base_coords.shape[0], rounding_mode="floor")
    base = segment - row_id * base_coords.shape[0]
    dj = target_coords[:, 2].index_select(0, target) - j.index_select(0, base)
    return base, target, torch.stack([rows.index_select(0, row_id), dj], 1)


def offset_rulebook(
    in_coords: Tensor,
    out_coords: Tensor,
    spatial_shape: tuple[int, int],
    offsets: Tensor | Sequence[Sequence[int]],
    identity: bool = False,
    max_per_output: int | None = None,
) -> RuleBook:
    """Rule book of "output site o reads input site o + d_k" for a list of offsets d_k.

    The input and output structures live on the same grid; they may differ (e.g. the sites active
    before voxel padding as inputs, the padded sites as outputs). Equals a dense correlation
    ``out(o) = sum_k W_k^T f(o + d_k)`` with f zero outside ``in_coords``, read at ``out_coords``.

    Look-ups are ``torch.searchsorted`` into sorted linear keys, from whichever side has fewer
    sites: for offset sets whose rows are runs of columns (discs, square kernels) two per site and
    kernel row (:func:`_interval_pairs`), otherwise one per site and offset (shifted keys).

    Args:
        in_coords: [M_in, 3] int64 (batch, i, j), sorted by linear key.
        out_coords: [M_out, 3] int64, sorted by linear key.
        spatial_shape: (H, W).
        offsets: K distinct (di, dj): Python ints (e.g. :func:`disc_offset_list`, :func:`kernel_offset_list`;
            analysed on the host once, memoised) or a [K, 2] int64 tensor (read back first).
        identity: the caller asserts ``in_coords is out_coords`` and offsets hold (0, 0): that
            offset becomes the rule book's ``identity_offset``.
        max_per_output: keep, per output, only the inputs of its first ``max_per_output`` offsets
            that have one (offsets in the given order, e.g. nearest first); the uncapped number of
            inputs of every output is kept in ``candidates``. None: keep all.

    Returns:
        the rule book (pairs grouped by offset); its memory is O(pairs), never O(H * W).
    """
    if max_per_output is not None and max_per_output < 1:
        raise ValueError(f"offset_rulebook: max_per_output must be >= 1 or None, got {max_per_output}")
    offsets = _as_offsets(offsets)
    if native.rulebook_native(in_coords, out_coords):
        return _native_rulebook(in_coords, out_coords, spatial_shape, offsets, identity, max_per_output)
    plan = _offset_plan(offsets) if offsets else None
    if plan is None or plan.intervals is None or max_per_output is not None:
        return _shifted_key_rulebook(in_coords, out_coords, spatial_shape, offsets, identity, max_per_output)
    tensors = _plan_tensors(offsets, out_coords.device)
    rows, first, last = tensors["intervals"].unbind(1)
    m_in, m_out, n_off = in_coords.shape[0], out_coords.shape[0], len(offsets)
    if m_in < m_out:  # from the inputs: outputs o = s - d, the mirrored offsets
        mirrored = (-rows.flip(0), -last.flip(0), -first.flip(0))
        s_idx, o_idx, minus_d = _interval_pairs(
            in_coords, out_coords, linear_keys(out_coords, spatial_shape), spatial_shape, *mirrored
        )
        d = -minus_d
    else:
        o_idx, s_idx, d = _interval_pairs(
            out_coords, in_coords, linear_keys(in_coords, spatial_shape), spatial_shape, rows, first, last
        )
    # The offset of each pair (input - output), then the pairs grouped by offset.
    k_idx = tensors["slot"].index_select(0, (d[:, 0] - plan.low[0]) * plan.width + d[:, 1] - plan.low[1])
    small = torch.int32 if n_off < 2**31 else torch.int64
    order = torch.sort(k_idx.to(small), stable=True).indices
    counts = tuple(counts_of(k_idx, n_off).tolist())
    identity_offset = plan.centre if identity else None
    return RuleBook(
        s_idx.index_select(0, order), o_idx.index_select(0, order), counts, m_in, m_out, identity_offset
    )


def _native_rulebook(
    in_coords: Tensor,
    out_coords: Tensor,
    spatial_shape: tuple[int, int],
    offsets: Offsets,
    identity: bool = False,
    max_per_output: int | None = None,
) -> RuleBook:
    """:func:`offset_rulebook` by the native op (:mod:`radet.modules.native`): the same pairs, in the same
    order (by offset, then output), and the same ``candidates``."""
    plan = _offset_plan(offsets) if offsets else None
    offset_tensor = (
        _plan_tensors(offsets, in_coords.device)["offsets"]
        if offsets
        else torch.zeros(0, 2, dtype=torch.int64)
    )
    in_index, out_index, counts, candidates = torch.ops.radet.offset_rulebook(
        in_coords, out_coords, spatial_shape[0], spatial_shape[1], offset_tensor, max_per_output or 0
    )
    return RuleBook(
        in_index,
        out_index,
        _counts_field(counts),
        in_coords.shape[0],
        out_coords.shape[0],
        plan.centre if identity and plan is not None else None,
        candidates if max_per_output is not None else None,
        _count_tensor=[counts],  # the op's own, for the native convolution
    )


def _shifted_key_rulebook(
    in_coords: Tensor,
    out_coords: Tensor,
    spatial_shape: tuple[int, int],
    offsets: Offsets,
    identity: bool = False,
    max_per_output: int | None = None,
) -> RuleBook:
    """:func:`offset_rulebook` by shifted keys, ``key(o + d) = key(o) + di * W + dj``: one look-up per
    site and offset (any offset set, and the ranks of a cap); a shift that leaves the grid wraps
    into another row or sample and is rejected on the pairs found (before ranking, for a cap)."""
    device = out_coords.device
    plan = _offset_plan(offsets) if offsets else None
    m_in, m_out, n_off = in_coords.shape[0], out_coords.shape[0], len(offsets)
    offsets = (
        _plan_tensors(offsets, device)["offsets"]
        if offsets
        else torch.zeros(0, 2, dtype=torch.int64, device=device)
    )
    in_keys = linear_keys(in_coords, spatial_shape)
    out_keys = in_keys if identity else linear_keys(out_coords, spatial_shape)
    shift = offsets[:, 0] * spatial_shape[1] + offsets[:, 1]  # key(o + d) - key(o), without wrap
    # Search from the smaller side (the rank of a cap needs the outputs' side).
    from_inputs = m_in < m_out and max_per_output is None
    base, target, sign = (in_keys, out_keys, -1) if from_inputs else (out_keys, in_keys, 1)
    n_base, n_target = base.numel(), target.numel()
    target_ext = torch.cat([target, target.new_full((1,), -1)])  # -1 matches no key: no clamp needed
    chunk = max(1, _LOOKUP_CHUNK // max(n_base, 1))
    seen = torch.zeros(m_out, dtype=torch.int64, device=device)  # inputs found so far per output
    ins, outs, ks = [], [], []
    for k0 in range(0, n_off, chunk):
        query = base[None, :] + sign * shift[k0 : k0 + chunk, None]  # [k, n_base], each row sorted
        pos = torch.searchsorted(target, query)
        found = target_ext[pos] == query
        if max_per_output is not None:  # base = outputs: rank among the offsets in order
            # wrapped shifts must not take a rank: check the bounds here, not on the pairs
            qi = out_coords[:, 1] + offsets[k0 : k0 + chunk, 0:1]
            qj = out_coords[:, 2] + offsets[k0 : k0 + chunk, 1:2]
            found &= (qi >= 0) & (qi < spatial_shape[0]) & (qj >= 0) & (qj < spatial_shape[1])
            rank = torch.cumsum(found, 0) + seen
            seen = rank[-1] if rank.shape[0] else seen
            found &= rank <= max_per_output
        flat = found.view(-1).nonzero().squeeze(1)
        hit = pos.view(-1).index_select(0, flat)
        k_idx = flat.div(n_base, rounding_mode="floor")
        base_idx = flat - k_idx * n_base
        in_idx, out_idx = (base_idx, hit) if from_inputs else (hit, base_idx)
        ins.append(in_idx)
        outs.append(out_idx)
        ks.append(k_idx + k0)
    in_index, out_index, k_all = torch.cat(ins), torch.cat(outs), torch.cat(ks)
    if n_target and n_base:
        # Reject shifts that left the grid: the site found must sit at exactly (i + di, j + dj).
        d = in_coords.index_select(0, in_index) - out_coords.index_select(0, out_index)
        off = offsets.index_select(0, k_all)
        ok = (d[:, 0] == 0) & (d[:, 1] == off[:, 0]) & (d[:, 2] == off[:, 1])
        keep = ok.nonzero().squeeze(1)
        in_index, out_index, k_all = (t.index_select(0, keep) for t in (in_index, out_index, k_all))
    counts = tuple(counts_of(k_all, n_off).tolist())
    identity_offset = plan.centre if identity and plan is not None else None
    return RuleBook(
        in_index,
        out_index,
        counts,
        m_in,
        m_out,
        identity_offset,
        seen if max_per_output is not None else None,
    )


def submanifold_rulebook(
    coords: Tensor,
    spatial_shape: tuple[int, int],
    kernel_size: int,
    dilation: int = 1,
    batch_size: int | None = None,
) -> RuleBook:
    """Rule book of a submanifold convolution: outputs = inputs, offsets centred on each site.

    Matches ``F.conv2d(dense, w, padding=dilation * (kernel_size // 2), dilation=dilation)`` read at
    the active sites.

    Built by symmetry: o reads o + d through d exactly when o + d reads o through -d, so only the
    offsets of the forward half (rows du > 0, and dv > 0 in row 0) are looked up, and each pair found
    is a pair of d and, swapped, of -d (for a fixed d, o + d grows with o: both lists stay in output
    order). Row 0 needs no search (its neighbours follow the site in key order); each other row of the
    half needs one ``torch.searchsorted`` a site, for the first site of its run of columns, then one
    comparison a site and column (int32 keys where they fit). The centre offset is the identity. The
    matches of every looked-up offset are stacked and read back once (their counts), then found by one
    ``nonzero_static`` of that size.

    Args:
        coords: [M, 3] int64 (batch, i, j), sorted by linear key.
        spatial_shape: (H, W).
        kernel_size: odd kernel size.
        dilation: kernel dilation.
        batch_size: the grid's samples (an upper bound on the batch indices); None reads it from the
            coordinates (a host read).
    """
    if kernel_size % 2 != 1:
        raise ValueError(f"submanifold convolution needs an odd kernel_size, got {kernel_size}")
    if native.rulebook_native(coords):  # every offset walked in C++ (no symmetry needed): the same pairs
        offsets = kernel_offset_list(kernel_size, dilation)
        return _native_rulebook(coords, coords, spatial_shape, offsets, identity=True)
    h, w = spatial_shape
    m, r, volume = coords.shape[0], kernel_size // 2, kernel_size * kernel_size
    centre, reach = volume // 2, r * dilation
    if batch_size is None:  # sorted by key: the last site has the largest batch index
        batch_size = int(coords[-1, 0]) + 1 if m else 1
    samples = max(batch_size, 1)
    keys = linear_keys(coords, spatial_shape)
    if (samples * h + reach + 1) * w < 2**31 - 1:  # int32 keys where every key looked up fits
        keys = keys.to(torch.int32)
    # A sentinel past the end, above every key looked up: a candidate position there never matches.
    keys_ext = torch.cat([keys, keys.new_full((1,), torch.iinfo(keys.dtype).max)])
    i, j = coords[:, 1], coords[:, 2]
    arange = torch.arange(m, device=coords.device)
    pairs: dict[int, tuple[Tensor, Tensor]] = {centre: (arange, arange)}  # offset -> (in, out)
    hits, positions, looked_up = [], [], []  # per offset of the forward half: [M] masks, candidates, k
    for du in range(r + 1):
        shift = du * dilation * w
        # Walk row i + du * dilation column by column from j - reach (row 0: from j + 1, the sites
        # after o): its sites are consecutive in key order from position ``first``, so with ``seen``
        # the sites passed so far, the candidate for column j + dv is the site at first + seen.
        if du == 0:
            first, columns = arange + 1, range(1, reach + 1)
        else:
            first, columns = torch.searchsorted(keys, keys + (shift - reach)), range(-reach, reach + 1)
        seen = torch.zeros_like(first)
        row_ok = i + du * dilation < h  # the row is in the same sample
        for dv in columns:
            pos = first + seen
            match = keys_ext.index_select(0, pos) == keys + (shift + dv)
            seen += match  # a site there (inside the grid or not) takes its place in the run
            if dv % dilation:
                continue
            hits.append(match & row_ok & (j >= -dv) & (j < w - dv))  # not wrapped into another row
            positions.append(pos)
            looked_up.append((du + r) * kernel_size + r + dv // dilation)
    if hits:
        hit = torch.stack(hits)  # [H, M]
        counts = hit.sum(1).tolist()  # the one read-back: every looked-up offset's pair count
        # row-major: by offset, then by output site
        flat = torch.nonzero_static(hit.view(-1), size=sum(counts)).squeeze(1)
        outs_all = flat.remainder(m) if m else flat
        ins_all = torch.stack(positions).view(-1).index_select(0, flat)
        for k, out, inp in zip(looked_up, outs_all.split(counts), ins_all.split(counts), strict=True):
            pairs[k] = (inp, out)  # o reads o + d, in output order ...
            pairs[volume - 1 - k] = (out, inp)  # ... so o + d reads o through -d, also in output order
    ins, outs = zip(*(pairs[k] for k in range(volume)), strict=True)
    counts = tuple(t.numel() for t in ins)
    return RuleBook(torch.cat(ins), torch.cat(outs), counts, m, m, centre)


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
    m, volume = coords.shape[0], kernel_size * kernel_size
    ok, cand = _strided_candidates(coords, out_shape, kernel_size, stride)
    in_idx, k_idx = ok.nonzero(as_tuple=True)
    out_keys, out_idx = torch.unique(cand[in_idx, k_idx], sorted=True, return_inverse=True)
    neighbors = torch.full((out_keys.numel(), volume), m, dtype=torch.int64, device=coords.device)
    neighbors[out_idx, k_idx] = in_idx  # one input per (output, offset): the map is injective
    return decode_keys(out_keys, out_shape), RuleBook.from_neighbors(neighbors, m)
