"""Intersection-over-union of oriented boxes in bird's-eye view, vectorised in pure torch.

Method: the footprint of box ``a`` (a convex quadrilateral) is clipped by the four half-planes
of box ``b`` (Sutherland-Hodgman), for all pairs at once, with polygons held in fixed-size
vertex buffers plus a vertex count; the intersection area is the shoelace sum of the clipped
polygon. No loop runs over boxes, only over the 4 clipping edges, so the same code runs on
CPU and CUDA.

Robustness, by construction:

- a vertex exactly on a clipping line counts as inside and a crossing point is emitted only for a
  strict sign change, so shared edges, shared corners, identical boxes and touching boxes emit
  no spurious vertices: identical boxes give 1 and touching boxes 0, up to the rounding of their
  corners;
- crossing points are computed only where the two signed distances differ in sign, so their
  denominator is never zero: zero-size and tiny boxes give IoU 0 (or the right ratio), not NaN;
- coordinates are taken relative to the centre of ``a`` before building corners, so boxes far
  from the origin lose no precision to cancellation;
- pairs whose circumscribed circles are apart skip the clipping entirely (their IoU is 0).

A box with a non-finite ``x, y, w, l`` or ``yaw`` has IoU NaN with every box it is compared to.
The result is differentiable with respect to the box parameters (checked against finite
differences); at the kinks (identical or touching boxes) the gradient is finite, one-sided.
"""

from __future__ import annotations

import torch
from torch import Tensor

from radet.modules.boxes import BEV_MIN_DIM, BoxColumn, corners_from_bev_params
from radet.modules.graph_mode import in_graph_mode

__all__ = ["rotated_iou_bev", "rotated_iou_bev_aligned"]

# Clipping a convex quadrilateral by 4 half-planes leaves at most 8 vertices in exact arithmetic
# (each clip adds at most one). Rounding on nearly collinear vertices could add a spurious pair of
# crossings, so the buffers have room for one such pair (never needed in 500k adversarial
# near-identical pairs tried; 10 slots cost ~10 % more time than 8, 16 slots ~2x). A polygon
# that still overflows drops its last vertices.
_MAX_VERTICES = 10

# Default number of candidate pairs clipped at once; peak memory is ~1.5 kB per pair in float32
# (twice that in float64).
DEFAULT_PAIRS_PER_CHUNK = 1 << 16

_BEV_COLUMNS = [BoxColumn.X, BoxColumn.Y, BoxColumn.W, BoxColumn.L, BoxColumn.YAW]


def _bev_params(boxes: Tensor, name: str, dtype: torch.dtype) -> Tensor:
    """``[..., >=7]`` boxes -> ``[..., 5]`` ``(x, y, w, l, yaw)`` in ``dtype``."""
    if boxes.dim() < 1 or boxes.shape[-1] < BEV_MIN_DIM:
        raise ValueError(
            f"{name} must have shape [..., >={BEV_MIN_DIM}] (x, y, z, w, l, h, yaw, ...), "
            f"got {tuple(boxes.shape)}"
        )
    return boxes[..., _BEV_COLUMNS].to(dtype)


def _compute_dtype(a: Tensor, b: Tensor) -> torch.dtype:
    for name, t in (("a", a), ("b", b)):
        if not t.is_floating_point():
            raise TypeError(f"{name} must be a floating-point tensor, got {t.dtype}")
    if a.device != b.device:
        raise ValueError(f"a and b must be on the same device, got {a.device} and {b.device}")
    # Half precision is too coarse for the clipping arithmetic.
    return torch.promote_types(torch.promote_types(a.dtype, b.dtype), torch.float32)


def _may_overlap(pa: Tensor, pb: Tensor) -> Tensor:
    """True where the circumscribed circles of the footprints meet, or a parameter is not finite.

    ``pa``, ``pb``: broadcastable ``[..., 5]`` ``(x, y, w, l, yaw)``. Returns bool ``[...]``.
    """
    radius_a = 0.5 * torch.hypot(pa[..., 2], pa[..., 3])
    radius_b = 0.5 * torch.hypot(pb[..., 2], pb[..., 3])
    distance = torch.hypot(pa[..., 0] - pb[..., 0], pa[..., 1] - pb[..., 1])
    not_finite = ~torch.isfinite(pa).all(dim=-1) | ~torch.isfinite(pb).all(dim=-1)
    return (distance <= radius_a + radius_b) | not_finite


def _clip_by_half_plane(poly: Tensor, count: Tensor, p0: Tensor, p1: Tensor) -> tuple[Tensor, Tensor]:
    """One Sutherland-Hodgman step: keep the part of each polygon left of the line p0 -> p1.

    Args:
        poly: ``[P, S, 2]`` vertices; the first ``count`` of each row form the polygon in order.
        count: ``[P]`` int64 number of vertices in use.
        p0, p1: ``[P, 2]`` directed clipping edge; "inside" is its left side (the inside of a
            counter-clockwise polygon).

    Returns:
        The clipped polygons in the same ``[P, S, 2]`` / ``[P]`` form.
    """
    num_pairs, slots, _ = poly.shape
    slot = torch.arange(slots, device=poly.device)
    in_use = slot < count[:, None]  # [P, S]
    # Index of the next vertex, cyclically within the first `count` slots.
    nxt = torch.where(slot + 1 < count[:, None], slot + 1, 0)

    edge = p1 - p0  # [P, 2]
    rel = poly - p0[:, None, :]
    # Signed distance times |edge| (the scale cancels in the crossing parameter); > 0 is inside.
    dist = edge[:, None, 0] * rel[..., 1] - edge[:, None, 1] * rel[..., 0]  # [P, S]
    dist_next = dist.gather(1, nxt)
    vert_next = poly.gather(1, nxt[..., None].expand(-1, -1, 2))

    emit_vertex = in_use & (dist >= 0)
    # Strict sign change only: a vertex on the line is emitted once, as itself.
    emit_crossing = in_use & (((dist > 0) & (dist_next < 0)) | ((dist < 0) & (dist_next > 0)))
    denom = torch.where(emit_crossing, dist - dist_next, torch.ones_like(dist))
    t = torch.where(emit_crossing, dist / denom, torch.zeros_like(dist))
    crossing = poly + t[..., None] * (vert_next - poly)

    # Candidates in polygon order: vertex i, then the crossing on edge (i, i+1).
    candidates = torch.stack([poly, crossing], dim=2).reshape(num_pairs, 2 * slots, 2)
    emit = torch.stack([emit_vertex, emit_crossing], dim=2).reshape(num_pairs, 2 * slots)
    # Compact the emitted candidates to the front; the rest go to a discarded extra slot.
    target = emit.cumsum(dim=1) - 1
    target = torch.where(emit & (target < slots), target, slots)
    out = poly.new_zeros(num_pairs, slots + 1, 2)
    out.scatter_(1, target[..., None].expand(-1, -1, 2), candidates)
    return out[:, :slots], emit.sum(dim=1).clamp(max=slots)


def _polygon_area(poly: Tensor, count: Tensor) -> Tensor:
    """Shoelace area of ``[P, S, 2]`` polygons with ``[P]`` vertices in use (signed, CCW > 0)."""
    slots = poly.shape[1]
    slot = torch.arange(slots, device=poly.device)
    in_use = slot < count[:, None]
    nxt = torch.where(slot + 1 < count[:, None], slot + 1, 0)
    vert_next = poly.gather(1, nxt[..., None].expand(-1, -1, 2))
    cross = poly[..., 0] * vert_next[..., 1] - poly[..., 1] * vert_next[..., 0]
    return 0.5 * torch.where(in_use, cross, torch.zeros_like(cross)).sum(dim=1)


def _iou_of_params(pa: Tensor, pb: Tensor) -> Tensor:
    """Exact BEV IoU of aligned pairs ``[P, 5]`` x ``[P, 5]`` of ``(x, y, w, l, yaw)`` -> ``[P]``."""
    num_pairs = pa.shape[0]
    origin = pa[:, 0:2]  # work relative to the centre of a, for precision
    corners_a = corners_from_bev_params(pa[:, 0:2] - origin, pa[:, 2], pa[:, 3], pa[:, 4])  # [P, 4, 2]
    corners_b = corners_from_bev_params(pb[:, 0:2] - origin, pb[:, 2], pb[:, 3], pb[:, 4])

    poly = pa.new_zeros(num_pairs, _MAX_VERTICES, 2)
    poly[:, :4] = corners_a
    count = torch.full((num_pairs,), 4, dtype=torch.int64, device=pa.device)
    for k in range(4):
        poly, count = _clip_by_half_plane(poly, count, corners_b[:, k], corners_b[:, (k + 1) % 4])

    area_a = pa[:, 2] * pa[:, 3]
    area_b = pb[:, 2] * pb[:, 3]
    # Rounding can leave the area marginally outside its true range [0, min(area_a, area_b)].
    inter = torch.minimum(_polygon_area(poly, count).clamp_min(0.0), torch.minimum(area_a, area_b))
    union = area_a + area_b - inter
    # union == 0 only when both boxes have zero area, and then inter == 0: IoU 0, not NaN.
    iou = inter / union.clamp_min(torch.finfo(union.dtype).tiny)
    finite = torch.isfinite(pa).all(dim=1) & torch.isfinite(pb).all(dim=1)
    return torch.where(finite, iou, torch.full_like(iou, float("nan")))


def _iou_at(pa: Tensor, pb: Tensor, index_a: Tensor, index_b: Tensor, pairs_per_chunk: int) -> Tensor:
    """IoU of the pairs ``(pa[index_a[i]], pb[index_b[i]])``, clipped in chunks -> ``[len(index_a)]``."""
    out = pa.new_empty(index_a.shape[0])
    for start in range(0, index_a.shape[0], pairs_per_chunk):
        stop = start + pairs_per_chunk
        out[start:stop] = _iou_of_params(pa[index_a[start:stop]], pb[index_b[start:stop]])
    return out


def rotated_iou_bev(a: Tensor, b: Tensor, *, pairs_per_chunk: int = DEFAULT_PAIRS_PER_CHUNK) -> Tensor:
    """Pairwise bird's-eye-view IoU of oriented boxes.

    Args:
        a: ``[N, >=7]`` boxes ``(x, y, z, w, l, h, yaw, ...)`` (metres, radians); only
            ``x, y, w, l, yaw`` are read. Sizes must be non-negative.
        b: ``[M, >=7]`` boxes, same frame as ``a`` and on the same device.
        pairs_per_chunk: how many overlapping candidate pairs are clipped at once (memory bound).

    Returns:
        ``[N, M]`` IoU in ``[0, 1]``, in float32 or the wider of the input dtypes. Zero-area boxes
        have IoU 0; a box with a non-finite footprint parameter has IoU NaN.
    """
    dtype = _compute_dtype(a, b)
    if a.dim() != 2 or b.dim() != 2:
        raise ValueError(f"a and b must be 2-D [N, >=7] and [M, >=7], got {tuple(a.shape)}, {tuple(b.shape)}")
    if pairs_per_chunk < 1:
        raise ValueError(f"pairs_per_chunk must be >= 1, got {pairs_per_chunk}")
    pa, pb = _bev_params(a, "a", dtype), _bev_params(b, "b", dtype)
    num_a, num_b = pa.shape[0], pb.shape[0]
    out = pa.new_zeros(num_a, num_b)
    if in_graph_mode():  # one overlap test and one clipping of every pair that may overlap (no loop)
        index_a, index_b = torch.nonzero(_may_overlap(pa[:, None, :], pb[None, :, :]), as_tuple=True)
        out[index_a, index_b] = _iou_of_params(pa[index_a], pb[index_b])
        return out
    if num_a == 0 or num_b == 0:
        return out
    # The overlap test is cheap but still N x M: do it in row blocks so memory stays bounded.
    rows_per_block = max(1, (pairs_per_chunk * 16) // num_b)
    for row0 in range(0, num_a, rows_per_block):
        block = pa[row0 : row0 + rows_per_block]
        index_a, index_b = torch.nonzero(_may_overlap(block[:, None, :], pb[None, :, :]), as_tuple=True)
        if index_a.numel() > 0:
            values = _iou_at(block, pb, index_a, index_b, pairs_per_chunk)
            out[row0 + index_a, index_b] = values
    return out


def rotated_iou_bev_aligned(
    a: Tensor, b: Tensor, *, pairs_per_chunk: int = DEFAULT_PAIRS_PER_CHUNK
) -> Tensor:
    """Bird's-eye-view IoU of corresponding boxes: ``iou[...] = IoU(a[...], b[...])``.

    Args:
        a: ``[..., >=7]`` boxes ``(x, y, z, w, l, h, yaw, ...)`` (metres, radians).
        b: ``[..., >=7]`` boxes whose leading shape broadcasts with that of ``a``.
        pairs_per_chunk: how many overlapping pairs are clipped at once (memory bound).

    Returns:
        ``[...]`` (the broadcast leading shape) IoU, conventions as :func:`rotated_iou_bev`.
    """
    dtype = _compute_dtype(a, b)
    if pairs_per_chunk < 1:
        raise ValueError(f"pairs_per_chunk must be >= 1, got {pairs_per_chunk}")
    pa, pb = _bev_params(a, "a", dtype), _bev_params(b, "b", dtype)
    lead_shape = torch.broadcast_shapes(pa.shape[:-1], pb.shape[:-1])
    pa = pa.expand(*lead_shape, 5).reshape(-1, 5)
    pb = pb.expand(*lead_shape, 5).reshape(-1, 5)
    out = pa.new_zeros(pa.shape[0])
    (index,) = torch.nonzero(_may_overlap(pa, pb), as_tuple=True)
    if index.numel() > 0:
        out[index] = _iou_at(pa, pb, index, index, pairs_per_chunk)
    return out.reshape(lead_shape)
