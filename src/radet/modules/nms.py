"""Greedy non-maximum suppression of oriented boxes by bird's-eye-view IoU.

Greedy NMS: visit boxes by descending score; keep a box unless a box kept before it overlaps it
with IoU strictly greater than the threshold. Ties in score are visited in index order (stable
sort), so the result is deterministic. The IoU matrix of all candidates is computed once,
vectorised (:func:`radet.modules.rotated_iou.rotated_iou_bev`); only the greedy pass loops, once
per kept box, on the CPU. Meant for the top-K candidates of a detection head (K in the hundreds).

Which form runs:
- :func:`batched_nms_rotated` on CPU float32 / float64 boxes, outside tracing, with the native ops selected
  and built (:func:`radet.modules.native.rulebook_native`): the native op ``torch.ops.radet.nms_rotated``
  (csrc/nms_rotated.cpp), the whole greedy per-class pass in one call, clipping only the pairs the pass
  needs, in double precision; it keeps the same boxes in the same order as the torch form.
- otherwise (CUDA, half precision, ``RADET_NATIVE=0``, no build) the torch form above;
  :func:`nms_rotated` and :func:`batched_nms_rotated_mask` always run in torch.
- in graph mode (:func:`batched_nms_rotated_graph`, what an export traces) the native op where it runs (the
  exported graph then holds it as one node), else :func:`batched_nms_rotated_mask`.
"""

from __future__ import annotations

import torch
from torch import Tensor
from torch._higher_order_ops import while_loop

from radet.modules import native
from radet.modules.boxes import BEV_MIN_DIM
from radet.modules.rotated_iou import rotated_iou_bev

__all__ = ["batched_nms_rotated", "batched_nms_rotated_graph", "batched_nms_rotated_mask", "nms_rotated"]


def _check_inputs(boxes: Tensor, scores: Tensor, iou_threshold: float) -> None:
    if boxes.dim() != 2:
        raise ValueError(f"boxes must have shape [N, >=7], got {tuple(boxes.shape)}")
    if scores.shape != boxes.shape[:1]:
        raise ValueError(f"scores must have shape [{boxes.shape[0]}], got {tuple(scores.shape)}")
    if not 0.0 <= float(iou_threshold) <= 1.0:
        raise ValueError(f"iou_threshold must be in [0, 1], got {iou_threshold!r}")
    if bool(torch.isnan(scores).any()):
        raise ValueError(f"scores contain {int(torch.isnan(scores).sum())} NaN value(s)")


def _native_takes(boxes: Tensor, scores: Tensor, labels: Tensor) -> bool:
    """Whether the native op runs :func:`batched_nms_rotated` on these (checked) inputs; boxes with too few
    columns go to the torch form, which reports them as it always has."""
    return (
        boxes.dtype in (torch.float32, torch.float64)
        and boxes.shape[1] >= BEV_MIN_DIM
        and native.rulebook_native(boxes, scores, labels)
    )


def _greedy(suppresses: Tensor) -> Tensor:
    """Greedy pass over ``[K, K]`` bool ``suppresses[i, j]`` (candidates already in visit order).

    Returns the int64 positions (ascending) of the kept candidates.
    """
    num = suppresses.shape[0]
    removed = torch.zeros(num, dtype=torch.bool)
    kept = []
    # Jump from one surviving candidate to the next; each step costs one row OR.
    position = 0
    while position < num:
        kept.append(position)
        removed |= suppresses[position]
        survivors = torch.nonzero(~removed[position + 1 :])
        if survivors.numel() == 0:
            break
        position += 1 + int(survivors[0])
    return torch.tensor(kept, dtype=torch.int64)


def nms_rotated(boxes: Tensor, scores: Tensor, iou_threshold: float) -> Tensor:
    """Greedy NMS of oriented boxes by BEV IoU.

    Args:
        boxes: ``[N, >=7]`` boxes ``(x, y, z, w, l, h, yaw, ...)`` in one frame (metres, radians).
        scores: ``[N]`` confidence, higher is better.
        iou_threshold: a box is suppressed by a higher-scored kept box when their IoU is
            strictly greater than this.

    Returns:
        ``[K]`` int64 indices into ``boxes`` of the kept boxes, by descending score, on the
        device of ``boxes``. Boxes whose IoU is NaN (non-finite footprint) suppress nothing and
        are not suppressed.
    """
    _check_inputs(boxes, scores, iou_threshold)
    order = torch.sort(scores, descending=True, stable=True).indices
    if order.numel() == 0:
        return order
    iou = rotated_iou_bev(boxes[order], boxes[order])
    # Only earlier (higher-scored) boxes may suppress later ones; a box never suppresses itself.
    suppresses = torch.triu(iou > iou_threshold, diagonal=1).cpu()
    return order[_greedy(suppresses).to(order.device)]


def batched_nms_rotated(boxes: Tensor, scores: Tensor, labels: Tensor, iou_threshold: float) -> Tensor:
    """Greedy NMS run independently per class; boxes of different labels never suppress each other.

    Each class is suppressed on its own (exact per-class greedy NMS), rather than by the usual
    trick of shifting each class far away: that trick only holds if the shift exceeds every
    box's extent, and in float32 a large shift costs the IoU its precision.

    Args:
        boxes: ``[N, >=7]`` boxes ``(x, y, z, w, l, h, yaw, ...)`` (metres, radians).
        scores: ``[N]`` confidence.
        labels: ``[N]`` integer class of each box.
        iou_threshold: as in :func:`nms_rotated`.

    Returns:
        ``[K]`` int64 indices of the kept boxes of all classes together, by descending score
        (ties by index).
    """
    _check_inputs(boxes, scores, iou_threshold)
    if labels.shape != scores.shape:
        raise ValueError(f"labels must have shape [{boxes.shape[0]}], got {tuple(labels.shape)}")
    if labels.is_floating_point() or labels.is_complex():
        raise TypeError(f"labels must be an integer tensor, got {labels.dtype}")
    if _native_takes(boxes, scores, labels):
        # Indices only, so no autograd through the op; any integer label casts to int64 without merging two.
        return torch.ops.radet.nms_rotated(
            boxes.detach(), scores.detach(), labels.to(torch.int64), float(iou_threshold)
        )
    kept = [
        index[nms_rotated(boxes[index], scores[index], iou_threshold)]
        for index in (torch.nonzero(labels == label, as_tuple=True)[0] for label in torch.unique(labels))
    ]
    if not kept:
        return torch.zeros(0, dtype=torch.int64, device=boxes.device)
    merged = torch.sort(torch.cat(kept)).values  # ascending index, so the stable sort breaks ties by it
    return merged[torch.sort(scores[merged], descending=True, stable=True).indices]


def batched_nms_rotated_mask(
    boxes: Tensor, scores: Tensor, labels: Tensor, valid: Tensor, iou_threshold: float
) -> tuple[Tensor, Tensor]:
    """:func:`batched_nms_rotated` in graph mode (:mod:`radet.modules.graph_mode`): fixed sizes, no host read.

    The greedy pass jumps from one surviving candidate to the next, in score order, as the eager pass
    does: each step keeps one candidate and removes every later one of its label that it overlaps by
    IoU > ``iou_threshold``. It is a ``while_loop`` (one traced step, as many iterations as boxes are
    kept), not an unrolled loop over the ``N`` slots. The kept candidates and their order are those of
    :func:`batched_nms_rotated` on the valid candidates (ties in score by index).

    Args:
        boxes: ``[N, >=7]``; scores: ``[N]``; labels: ``[N]`` int; valid: ``[N]`` bool, the candidates
            that take part (the others are neither kept nor suppress).
        iou_threshold: as in :func:`nms_rotated`.

    Returns:
        (order ``[N]`` int64, the candidates by descending score with the invalid ones last; kept ``[N]``
        bool, in that order).
    """
    order = torch.sort(torch.where(valid, scores, -torch.inf), descending=True, stable=True).indices
    boxes, labels, keep = boxes[order], labels[order], valid[order]
    iou = rotated_iou_bev(boxes, boxes)
    suppresses = torch.triu((iou > iou_threshold) & (labels[:, None] == labels[None, :]), diagonal=1)
    num = boxes.shape[0]
    index = torch.arange(num, device=boxes.device)

    def next_alive(position: Tensor, alive: Tensor) -> Tensor:  # the first alive slot after it, or num
        later = alive & (index > position)
        return torch.where(later.any(), torch.argmax(later.to(torch.int32)), num)

    def more(position: Tensor, kept: Tensor, alive: Tensor) -> Tensor:
        return position < num

    def step(position: Tensor, kept: Tensor, alive: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        row = suppresses.index_select(0, position.view(1)).squeeze(0)
        alive = alive & ~row
        return next_alive(position, alive), kept | (index == position), alive

    first = next_alive(torch.full((), -1, dtype=torch.int64, device=boxes.device), keep)
    _, kept, _ = while_loop(more, step, (first, torch.zeros_like(keep), keep))
    return order, kept


def batched_nms_rotated_graph(
    boxes: Tensor, scores: Tensor, labels: Tensor, valid: Tensor, iou_threshold: float
) -> Tensor:
    """:func:`batched_nms_rotated` of the ``valid`` candidates in graph mode (no host read, no data branch).

    Where the native op takes the inputs (:func:`_native_takes`) it runs on the valid candidates (their
    number and the number kept are data-dependent sizes of the graph); otherwise the fixed-size
    :func:`batched_nms_rotated_mask`. The same boxes in the same order either way.

    Args:
        boxes: ``[N, >=7]``; scores: ``[N]``; labels: ``[N]`` int; valid: ``[N]`` bool.
        iou_threshold: as in :func:`nms_rotated`.

    Returns:
        ``[K]`` int64 indices into ``boxes`` of the kept candidates, by descending score (ties by index).
    """
    if _native_takes(boxes, scores, labels):
        candidates = valid.nonzero().squeeze(1)
        kept = torch.ops.radet.nms_rotated(
            boxes.index_select(0, candidates),
            scores.index_select(0, candidates),
            labels.index_select(0, candidates).to(torch.int64),
            float(iou_threshold),
        )
        return candidates.index_select(0, kept)
    order, kept = batched_nms_rotated_mask(boxes, scores, labels, valid, iou_threshold)
    return order[kept.nonzero().squeeze(1)]
