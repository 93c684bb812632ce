"""Greedy rotated NMS: hand cases, and equality with a brute-force greedy NMS on shapely IoU."""

from __future__ import annotations

import math

import numpy as np
import pytest
import shapely
import torch
from shapely import affinity
from shapely.geometry import Polygon
from shapely.geometry import box as shapely_box

from radet.modules.graph_mode import graph_mode
from radet.modules.nms import batched_nms_rotated, batched_nms_rotated_mask, nms_rotated

F64 = torch.float64


def box(x=0.0, y=0.0, w=2.0, l=2.0, yaw=0.0) -> list[float]:
    return [x, y, 0.0, w, l, 1.5, yaw, 0.0, 0.0]


def as_tensor(rows: list[list[float]]) -> torch.Tensor:
    return torch.tensor(rows, dtype=F64)


def shapely_footprint(b: list[float]) -> Polygon:
    """Oracle footprint: an l x w rectangle along +x, rotated by yaw about its centre, then moved."""
    x, y, _, w, l, _, yaw = b[:7]
    rect = affinity.rotate(shapely_box(-l / 2, -w / 2, l / 2, w / 2), yaw, origin=(0, 0), use_radians=True)
    return affinity.translate(rect, x, y)


def shapely_iou_matrix(rows: list[list[float]]) -> np.ndarray:
    polygons = np.array([shapely_footprint(r) for r in rows], dtype=object)
    inter = shapely.area(shapely.intersection(polygons[:, None], polygons[None, :]))
    areas = shapely.area(polygons)
    return inter / (areas[:, None] + areas[None, :] - inter)


def brute_force_nms(iou: np.ndarray, scores: list[float], threshold: float) -> list[int]:
    """Textbook greedy NMS: repeatedly take the best remaining box and drop those it overlaps."""
    remaining = sorted(range(len(scores)), key=lambda i: (-scores[i], i))
    kept = []
    while remaining:
        best = remaining.pop(0)
        kept.append(best)
        remaining = [i for i in remaining if iou[best, i] <= threshold]
    return kept


def clustered_boxes(n: int, seed: int) -> tuple[torch.Tensor, torch.Tensor]:
    """[n, 9] boxes in a few clusters (so that many overlap) and [n] distinct scores."""
    generator = torch.Generator().manual_seed(seed)
    centres = (torch.rand(6, 2, generator=generator, dtype=F64) * 2 - 1) * 20
    headings = (torch.rand(6, generator=generator, dtype=F64) * 2 - 1) * math.pi
    cluster = torch.randint(0, 6, (n,), generator=generator)
    boxes = torch.zeros(n, 9, dtype=F64)
    boxes[:, 0:2] = centres[cluster] + torch.randn(n, 2, generator=generator, dtype=F64) * 0.8
    boxes[:, 3] = 1.5 + torch.rand(n, generator=generator, dtype=F64)
    boxes[:, 4] = 2.0 + 3.0 * torch.rand(n, generator=generator, dtype=F64)
    boxes[:, 5] = 1.5
    # Mostly the cluster's heading, like duplicate detections of one object; a few turned by pi/2.
    turned = (torch.rand(n, generator=generator) < 0.2).to(F64) * math.pi / 2
    boxes[:, 6] = headings[cluster] + turned + torch.randn(n, generator=generator, dtype=F64) * 0.3
    scores = torch.rand(n, generator=generator, dtype=F64)
    return boxes, scores


def test_higher_score_of_two_overlapping_boxes_is_kept():
    boxes = as_tensor([box(x=0.0), box(x=0.2, yaw=0.1)])
    assert nms_rotated(boxes, torch.tensor([0.3, 0.9]), 0.5).tolist() == [1]
    assert nms_rotated(boxes, torch.tensor([0.9, 0.3]), 0.5).tolist() == [0]


def test_overlap_below_threshold_keeps_both_in_score_order():
    boxes = as_tensor([box(x=0.0), box(x=1.0)])  # IoU 1/3
    assert nms_rotated(boxes, torch.tensor([0.4, 0.8]), 0.5).tolist() == [1, 0]
    assert nms_rotated(boxes, torch.tensor([0.4, 0.8]), 0.3).tolist() == [1]


def test_chain_suppressed_box_does_not_suppress():
    # IoU(A, B) = IoU(B, C) = 1/3, IoU(A, C) = 0.
    boxes = as_tensor([box(x=0.0), box(x=1.0), box(x=2.0)])
    assert nms_rotated(boxes, torch.tensor([0.9, 0.8, 0.7]), 0.3).tolist() == [0, 2]
    # With B on top it removes both neighbours.
    assert nms_rotated(boxes, torch.tensor([0.8, 0.9, 0.7]), 0.3).tolist() == [1]


def test_threshold_is_strict_and_ties_go_to_the_lower_index():
    # Exactly representable IoUs: 1 for identical axis-aligned squares, 0 for touching ones.
    boxes = as_tensor([box(), box(), box(x=2.0)])
    scores = torch.tensor([0.5, 0.5, 0.5])
    assert nms_rotated(boxes, scores, 1.0).tolist() == [0, 1, 2]
    assert nms_rotated(boxes, scores, 0.99).tolist() == [0, 2]
    assert nms_rotated(boxes[1:], scores[1:], 0.0).tolist() == [0, 1]
    rotated = as_tensor([box(yaw=0.3), box(yaw=0.3)])
    assert nms_rotated(rotated, torch.tensor([0.2, 0.7]), 0.99).tolist() == [1]


def test_empty_input_and_bad_arguments():
    kept = nms_rotated(torch.zeros(0, 9), torch.zeros(0), 0.5)
    assert kept.shape == (0,) and kept.dtype == torch.int64
    boxes = as_tensor([box()])
    with pytest.raises(ValueError, match="scores"):
        nms_rotated(boxes, torch.zeros(2), 0.5)
    with pytest.raises(ValueError, match="iou_threshold"):
        nms_rotated(boxes, torch.zeros(1), 1.5)
    with pytest.raises(ValueError, match="NaN"):
        nms_rotated(boxes, torch.tensor([float("nan")]), 0.5)
    with pytest.raises(TypeError, match="integer"):
        batched_nms_rotated(boxes, torch.zeros(1), torch.zeros(1), 0.5)


@pytest.mark.parametrize(("seed", "threshold"), [(0, 0.1), (1, 0.3), (2, 0.5), (3, 0.6)])
def test_nms_equals_brute_force_greedy_on_shapely_iou(seed, threshold, device):
    boxes, scores = clustered_boxes(60, seed)
    iou = shapely_iou_matrix(boxes.tolist())
    # No pair may sit on the threshold within rounding, or the comparison would test rounding.
    assert np.abs(iou - threshold).min() > 1e-7
    expected = brute_force_nms(iou, scores.tolist(), threshold)
    assert 5 < len(expected) < 60  # something is suppressed and something survives
    kept = nms_rotated(boxes.to(device), scores.to(device), threshold)
    assert kept.device == boxes.to(device).device and kept.tolist() == expected
    assert nms_rotated(boxes.float().to(device), scores.float().to(device), threshold).tolist() == expected


def test_batched_nms_never_suppresses_across_classes():
    boxes = as_tensor([box(), box(x=0.1), box(x=0.2)])
    scores = torch.tensor([0.9, 0.8, 0.7])
    assert batched_nms_rotated(boxes, scores, torch.tensor([0, 1, 0]), 0.5).tolist() == [0, 1]
    assert batched_nms_rotated(boxes, scores, torch.tensor([0, 0, 0]), 0.5).tolist() == [0]
    assert batched_nms_rotated(boxes, scores, torch.tensor([2, 1, 0]), 0.5).tolist() == [0, 1, 2]
    # Equal scores across classes come out in index order.
    tied = torch.tensor([0.5, 0.5, 0.5])
    assert batched_nms_rotated(boxes, tied, torch.tensor([1, 0, 2]), 0.5).tolist() == [0, 1, 2]
    empty = batched_nms_rotated(boxes[:0], scores[:0], torch.zeros(0, dtype=torch.int64), 0.5)
    assert empty.shape == (0,)


def test_batched_nms_equals_per_class_brute_force(device):
    boxes, scores = clustered_boxes(80, seed=4)
    labels = torch.randint(0, 3, (80,), generator=torch.Generator().manual_seed(5))
    threshold = 0.3
    iou, score_list = shapely_iou_matrix(boxes.tolist()), scores.tolist()
    expected = []
    for label in range(3):
        members = [i for i in range(80) if int(labels[i]) == label]
        kept = brute_force_nms(iou[np.ix_(members, members)], [score_list[i] for i in members], threshold)
        expected += [members[k] for k in kept]
    expected.sort(key=lambda i: -score_list[i])
    result = batched_nms_rotated(boxes.to(device), scores.to(device), labels.to(device), threshold).tolist()
    assert result == expected
    # Class-agnostic NMS keeps fewer here, so the per-class split is what the test exercises.
    assert len(nms_rotated(boxes, scores, threshold)) < len(result)


@pytest.mark.parametrize("graph", [False, True])
def test_fixed_size_nms_equals_per_class_brute_force_on_the_valid_candidates(graph: bool):
    """The graph-mode NMS (fixed sizes: a validity mask instead of a compaction) keeps, in score order,
    what the textbook greedy NMS per class keeps of the valid candidates (shapely IoU)."""
    boxes, scores = clustered_boxes(90, seed=6)
    generator = torch.Generator().manual_seed(7)
    labels = torch.randint(0, 3, (90,), generator=generator)
    valid = torch.rand(90, generator=generator) < 0.7
    threshold = 0.3
    iou, score_list = shapely_iou_matrix(boxes.tolist()), scores.tolist()
    expected = []
    for label in range(3):
        members = [i for i in range(90) if int(labels[i]) == label and bool(valid[i])]
        kept = brute_force_nms(iou[np.ix_(members, members)], [score_list[i] for i in members], threshold)
        expected += [members[k] for k in kept]
    expected.sort(key=lambda i: -score_list[i])
    assert 10 < len(expected) < int(valid.sum())
    with graph_mode(graph):
        order, kept = batched_nms_rotated_mask(boxes, scores, labels, valid, threshold)
    assert order[kept].tolist() == expected
    assert not bool(kept[int(valid.sum()) :].any())  # the invalid candidates come last, never kept
