"""Fixed-radius nearest-neighbour search between two batched point sets, without a Q x S matrix.

Supports are bucketed on a hash grid whose cells are (slightly more than) the radius wide, keyed by
(batch, bucket) and sorted; each query scans the 3 x 3 buckets around its own with two
``torch.searchsorted`` calls per bucket, so only candidate pairs of the same batch element are
ever materialised.
"""

from __future__ import annotations

from typing import NamedTuple

import torch
from torch import Tensor

from radet.modules.graph_mode import check, in_graph_mode
from radet.modules.rulebook import kernel_offsets

# Buckets a bit wider than the radius: two points within r then always lie in adjacent buckets,
# even after float rounding of the bucket computation.
_BUCKET_MARGIN = 1.001


class RadiusPairs(NamedTuple):
    """Every (query, support) pair within the radius, ordered by (query, distance, support index).

    Attributes:
        query: [P] int64 query index of each pair.
        support: [P] int64 support index.
        rank: [P] int64 position of the pair among its query's pairs (0 = nearest).
        candidates: [Q] int64 pairs of each query.
    """

    query: Tensor
    support: Tensor
    rank: Tensor
    candidates: Tensor


def radius_pairs(
    query_xy: Tensor,
    query_batch: Tensor,
    support_xy: Tensor,
    support_batch: Tensor,
    radius: float,
) -> RadiusPairs:
    """All supports within ``radius`` of each query, as pairs (no cap, no padding).

    A support p is a neighbour of query q when both have the same batch index and
    ``||p - q||^2 <= radius^2`` (inclusive, computed in the inputs' dtype).

    Args:
        query_xy: [Q, D] float positions (metres for the BEV users), D = 2 or 3.
        query_batch: [Q] int batch index of each query.
        support_xy: [S, D] float positions.
        support_batch: [S] int batch index of each support.
        radius: search radius, > 0.

    Returns:
        :class:`RadiusPairs`; memory O(Q + S + pairs), never O(Q * S).
    """
    if radius <= 0:
        raise ValueError(f"radius_neighbors: need radius > 0, got {radius}")
    if query_xy.shape[1] != support_xy.shape[1] or query_xy.shape[1] not in (2, 3):
        raise ValueError(
            f"radius_neighbors: xy must be [N, 2] or [N, 3], got {query_xy.shape} / {support_xy.shape}"
        )
    device = query_xy.device
    n_q, n_s, dim = query_xy.shape[0], support_xy.shape[0], query_xy.shape[1]
    graph = in_graph_mode()  # no branch on the sizes, no read back (radet.modules.graph_mode)
    if not graph and (n_q == 0 or n_s == 0):
        empty = torch.zeros(0, dtype=torch.int64, device=device)
        return RadiusPairs(empty, empty, empty, torch.zeros(n_q, dtype=torch.int64, device=device))
    all_xy = torch.cat([query_xy, support_xy]).double()
    if graph:  # an origin point in the range: min and max of no points are defined (same pairs)
        all_xy = torch.cat([all_xy, all_xy.new_zeros((1, dim))])

    # Bucket indices >= 1 and < extent - 1, so the +-1 neighbour buckets never wrap into another row.
    cell = radius * _BUCKET_MARGIN
    origin = all_xy.min(0).values - cell
    buckets = torch.floor((all_xy - origin) / cell).long()
    q_bucket, s_bucket = buckets[:n_q], buckets[n_q : n_q + n_s]
    extent_tensor = buckets.max(0).values + 2
    if graph:
        check(torch.isfinite(all_xy).all(), "radius_neighbors: non-finite point coordinates")
        extent = list(extent_tensor.unbind(0))  # kept as tensors: no read back
    else:
        # One read back (a host sync on CUDA) for the bucket grid's extent and the finiteness check.
        *extent, finite = torch.cat([extent_tensor, torch.isfinite(all_xy).all().long()[None]]).tolist()
        if not finite:
            raise ValueError("radius_neighbors: non-finite point coordinates")

    def bucket_key(batch: Tensor, bucket: Tensor) -> Tensor:
        key = batch.long()
        for d in range(dim):
            key = key * extent[d] + bucket[..., d]
        return key

    s_keys, s_order = torch.sort(bucket_key(support_batch, s_bucket), stable=True)
    if dim == 2:
        off = kernel_offsets(3, 1, device)
    else:
        g = torch.arange(-1, 2, device=device)
        off = torch.stack(torch.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
    n_off = off.shape[0]
    q_keys = bucket_key(query_batch[:, None], q_bucket[:, None, :] + off).reshape(-1)  # [Q * n_off]
    lo = torch.searchsorted(s_keys, q_keys)
    count = torch.searchsorted(s_keys, q_keys, right=True) - lo

    # Expand (query, bucket) segments into candidate pairs: the segment of candidate p is the number of
    # segment ends <= p, a cumulative sum of the ends' histogram (no repeat_interleave, which reads its
    # repeats back on CUDA; and faster on the CPU too).
    ends = torch.cumsum(count, 0)
    if graph:  # a data-dependent size in the graph
        total = count.sum().item()
        torch._check(total >= 0)
    else:
        total = int(ends[-1])  # the one host sync of the expansion: the number of candidates
    seg = torch.zeros(total + 1, dtype=torch.int64, device=device).index_add_(0, ends, torch.ones_like(ends))
    seg = seg.cumsum(0)[:total]
    position = torch.arange(total, device=device)
    cand_s = s_order.index_select(0, position + (lo - (ends - count)).index_select(0, seg))
    cand_q = seg.div(n_off, rounding_mode="floor")  # segment = query * n_off + bucket offset
    d2 = (support_xy.index_select(0, cand_s) - query_xy.index_select(0, cand_q)).square().sum(1)
    keep = (d2 <= radius * radius).nonzero().squeeze(1)
    cand_s, cand_q, d2 = cand_s.index_select(0, keep), cand_q.index_select(0, keep), d2.index_select(0, keep)

    # Order by (query, distance, support index).
    s_bits, q_bits = (64, 64) if graph else (n_s.bit_length(), max(n_q - 1, 1).bit_length())
    if d2.dtype == torch.float32 and q_bits + 31 + s_bits <= 63:
        # One sort of the unique int64 key (q, d2, s): the bits of a float32 >= 0 order like its value.
        bits = d2.contiguous().view(torch.int32).long()
        order = torch.argsort((cand_q << (31 + s_bits)) | (bits << s_bits) | cand_s)
    else:
        # Sort by the unique pair key q * S + s, then stable sorts by distance and by query.
        order = torch.argsort(cand_q * n_s + cand_s)
        order = order.index_select(0, torch.argsort(d2.index_select(0, order), stable=True))
        order = order.index_select(0, torch.argsort(cand_q.index_select(0, order), stable=True))
    cand_s, cand_q = cand_s.index_select(0, order), cand_q.index_select(0, order)
    # (a scatter, not bincount, which reads its input's min and max back on CUDA)
    per_query = torch.zeros(n_q, dtype=torch.int64, device=device)
    per_query.index_add_(0, cand_q, torch.ones_like(cand_q))
    first_of_query = (torch.cumsum(per_query, 0) - per_query).index_select(0, cand_q)
    rank = torch.arange(cand_q.numel(), device=device) - first_of_query
    return RadiusPairs(cand_q, cand_s, rank, per_query)


def radius_neighbors(
    query_xy: Tensor,
    query_batch: Tensor,
    support_xy: Tensor,
    support_batch: Tensor,
    radius: float,
    max_neighbors: int | None = None,
) -> Tensor:
    """The nearest (at most ``max_neighbors``; None: all) supports within ``radius`` of each query,
    as a padded table (the pairs of :func:`radius_pairs`).

    Returns:
        [Q, N] int64 support indices ordered by increasing distance (ties: lower support index
        first), padded with the shadow index S; N = ``max_neighbors``, or the largest neighbour
        count (at least 1) when None.
    """
    if max_neighbors is not None and max_neighbors < 1:
        raise ValueError(f"radius_neighbors: need max_neighbors >= 1 or None, got {max_neighbors}")
    pairs = radius_pairs(query_xy, query_batch, support_xy, support_batch, radius)
    n_q, n_s = query_xy.shape[0], support_xy.shape[0]
    if max_neighbors is None:
        max_neighbors = max(int(pairs.candidates.max()) if n_q else 0, 1)
    out = torch.full((n_q, max_neighbors), n_s, dtype=torch.int64, device=query_xy.device)
    first = pairs.rank < max_neighbors
    out[pairs.query[first], pairs.rank[first]] = pairs.support[first]
    return out
