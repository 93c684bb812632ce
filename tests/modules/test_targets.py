"""Target assignment on hand-built cases, and the losses against their formulas."""

from __future__ import annotations

import math

import torch

from radet.modules.boxes import encode_box_targets
from radet.modules.targets import assign_targets, gaussian_focal_loss, regression_l1

RANGE = (-10.0, -10.0, 10.0, 10.0)


def _box(x: float, y: float, w: float = 2.0, l: float = 4.0, yaw: float = 0.0) -> list[float]:
    return [x, y, 0.8, w, l, 1.6, yaw, 1.0, 0.0]


def _assign(cells: list[tuple[int, float, float]], boxes: list[list[list[float]]], labels, group=(0,)):
    centres = torch.tensor([[x, y] for _, x, y in cells])
    batch = torch.tensor([b for b, _, _ in cells])
    most = max(len(b) for b in boxes)
    gt = torch.zeros((len(boxes), most, 9))
    gt_labels = torch.full((len(boxes), most), -1)
    mask = torch.zeros((len(boxes), most), dtype=torch.bool)
    for b, (sample, sample_labels) in enumerate(zip(boxes, labels, strict=True)):
        if sample:
            gt[b, : len(sample)] = torch.tensor(sample)
            gt_labels[b, : len(sample)] = torch.tensor(sample_labels)
            mask[b, : len(sample)] = True
    return assign_targets(centres, batch, 1.0, gt, gt_labels, mask, list(group), RANGE), gt


def test_empty_centre_cell_takes_the_nearest_active_cell() -> None:
    cells = [(0, 2.5, 0.5), (0, 1.5, 1.5), (0, -5.5, 0.5)]
    targets, gt = _assign(cells, [[_box(0.3, 0.4)]], [[0]])
    assert targets.positive_cells.tolist() == [1]  # (1.5, 1.5) is nearest to (0.3, 0.4)
    assert targets.heatmap[1, 0] == 1.0 and (targets.heatmap[[0, 2], 0] < 1).all()
    assert targets.heatmap[0, 0] > targets.heatmap[2, 0]  # Gaussian falls with distance
    expected = encode_box_targets(gt[0, :1], torch.tensor([[1.5, 1.5]]), 1.0)
    torch.testing.assert_close(targets.regression, expected)


def test_two_boxes_sharing_a_nearest_cell_get_different_cells() -> None:
    cells = [(0, 0.5, 0.5), (0, 3.5, 0.5)]
    boxes = [[_box(0.6, 0.6), _box(1.4, 0.5)]]  # both nearest to (0.5, 0.5); the first is closer
    targets, _ = _assign(cells, boxes, [[0, 0]])
    assignment = dict(zip(targets.positive_boxes.tolist(), targets.positive_cells.tolist(), strict=True))
    assert assignment == {0: 0, 1: 1}


def test_boxes_out_of_range_far_from_cells_or_of_other_groups_get_no_positive() -> None:
    cells = [(0, 0.5, 0.5), (1, 0.5, 0.5)]
    boxes = [[_box(12.0, 0.0), _box(0.5, 0.5)], [_box(8.0, 8.0, w=0.6, l=0.6)]]
    targets, _ = _assign(cells, boxes, [[0, 1], [0]], group=(0,))
    # out of range (x = 12), other class (label 1), and too far from sample 1's only cell
    assert targets.positive_cells.numel() == 0
    assert targets.heatmap.max() < 1e-3


def test_boxes_only_see_cells_of_their_own_sample() -> None:
    cells = [(1, 0.5, 0.5), (0, 2.5, 0.5)]
    targets, _ = _assign(cells, [[_box(0.5, 0.5)], []], [[0], []])
    assert targets.positive_cells.tolist() == [1]
    assert targets.heatmap[0, 0] == 0.0


def test_focal_and_l1_losses_match_their_formulas() -> None:
    logits = torch.tensor([[2.0, -1.0], [0.5, -3.0]])
    target = torch.tensor([[1.0, 0.3], [0.0, 0.9]])
    expected = 0.0
    for logit, t in zip(logits.flatten().tolist(), target.flatten().tolist(), strict=True):
        p = 1 / (1 + math.exp(-logit))
        expected += -((1 - p) ** 2) * math.log(p) if t == 1.0 else -((1 - t) ** 4) * p**2 * math.log(1 - p)
    torch.testing.assert_close(gaussian_focal_loss(logits, target), torch.tensor(expected))
    prediction = torch.ones((2, 10))
    regression = torch.zeros((2, 10))
    regression[0, 8:] = float("nan")  # unknown velocity is not a target
    weights = torch.arange(10.0)
    assert regression_l1(prediction, regression, weights).item() == weights.sum().item() * 2 - 17.0
