"""Greedy non-maximum suppression of oriented boxes by bird's-eye-view IoU.

Greedy NMS: visit boxes by descending score; keep a box unless a box kept before it overlaps it
with IoU strictly greater than the threshold. Ties in score are visited in index order (stable
sort), so the result is deterministic. The IoU matrix of all candidates is computed once,
vectorised (:func:`radet.modules.rotated_iou.rotated_iou_bev`); only the greedy pass loops, once
per kept box, on the CPU. Meant for the top-K candidates of a detection head (K in the hundreds).
"""

from __future__ import annotations

import torch
from torch import Tensor

from radet.modules.rotated_iou import rotated_iou_bev

__all__ = ["batched_nms_rotated", "nms_rotated"]


def _check_inputs(boxes: Tensor, scores: Tensor, iou_threshold: float) -> None:
    if boxes.dim() != 2:
        raise ValueError(f"boxes must have shape [N, >=7], got {tuple(boxes.shape)}")
    if scores.shape != boxes.shape[:1]:
        raise ValueError(f"scores must have shape [{boxes.shape[0]}], got {tuple(scores.shape)}")
    if not 0.0 <= float(iou_threshold) <= 1.0:
        raise ValueError(f"iou_threshold must be in [0, 1], got {iou_threshold!r}")
    if bool(torch.isnan(scores).any()):
        raise ValueError(f"scores contain {int(torch.isnan(scores).sum())} NaN value(s)")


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
    kept = [
        index[nms_rotated(boxes[index], scores[index], iou_threshold)]
        for index in (torch.nonzero(labels == label, as_tuple=True)[0] for label in torch.unique(labels))
    ]
    if not kept:
        return torch.zeros(0, dtype=torch.int64, device=boxes.device)
    merged = torch.sort(torch.cat(kept)).values  # ascending index, so the stable sort breaks ties by it
    return merged[torch.sort(scores[merged], descending=True, stable=True).indices]
