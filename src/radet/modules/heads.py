"""Fully sparse centre heads at several strides, and the decoding of their outputs into boxes.

A :class:`SparseCenterHead` holds one branch per (stride, class group), e.g. the paper's coarse
scale for large classes (car, truck, bus, trailer, construction_vehicle, barrier) and fine scale
for small ones (pedestrian, motorcycle, bicycle, traffic_cone). Each branch: SubMConv 3x3 + BN +
ReLU, then per active cell a heat-map logit per class of the group and the 10 regression values
of :func:`~radet.modules.boxes.encode_box_targets` (centre offset, z, log size, sin/cos yaw, velocity).

Losses: Gaussian focal loss on the heat-maps and L1 on the regression at the positives, each
normalised by the number of positives (targets in :mod:`radet.modules.targets`).
Decoding: sigmoid scores, top-K cells x classes per sample and branch (equal scores in cell order),
score threshold, boxes
decoded in the reference frame (log sizes clamped to [-4, 4]), then rotated-IoU NMS per class and
the best ``max_detections`` per sample.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import torch
from torch import Tensor, nn

from radet.modules.boxes import REG_DIM, RegColumn, decode_box_predictions
from radet.modules.graph_mode import in_graph_mode
from radet.modules.nms import batched_nms_rotated, batched_nms_rotated_graph
from radet.modules.sparse import BEVGrid, SparseBatchNorm, SparseGrid, SparseReLU, SubMConv2d
from radet.modules.targets import PRIOR_BIAS, assign_targets, gaussian_focal_loss, regression_l1


@dataclass
class BranchOutput:
    """Raw outputs of one branch: sites ``grid``, ``heatmap`` [M, C_group] logits, ``regression`` [M, 10]
    (:data:`~radet.modules.boxes.REG_DIM`)."""

    grid: SparseGrid
    heatmap: Tensor
    regression: Tensor


@dataclass
class Detections:
    """Boxes of one sample: ``boxes`` [K, 9] (reference frame), ``scores`` [K], ``labels`` [K] global ids."""

    boxes: Tensor
    scores: Tensor
    labels: Tensor


class HeadBranch(nn.Module):
    """One stride, one class group."""

    def __init__(self, in_channels: int, num_classes: int, hidden_channels: int = 64) -> None:
        super().__init__()
        self.shared = nn.Sequential(
            SubMConv2d(in_channels, hidden_channels, 3, bias=False),
            SparseBatchNorm(hidden_channels),
            SparseReLU(),
        )
        self.heatmap = nn.Linear(hidden_channels, num_classes)
        self.regression = nn.Linear(hidden_channels, REG_DIM)
        nn.init.constant_(self.heatmap.bias, PRIOR_BIAS)

    def forward(self, grid: SparseGrid) -> BranchOutput:
        hidden = self.shared(grid).features
        return BranchOutput(grid, self.heatmap(hidden), self.regression(hidden))


class SparseCenterHead(nn.Module):
    """Sparse centre heads over ``{stride: SparseGrid}`` features (a :class:`~radet.modules.contracts.Head`).

    Args:
        in_channels: channels of the backbone outputs (the detector passes its backbone's ``out_channels``).
        class_names: all detection classes (global label order).
        branches: {name: {"stride": s, "classes": [names]}}; every class in exactly one branch.
        geometry: base grid geometry (cell centres in metres).
        hidden_channels: channels of each branch's shared conv.
        heatmap_weight, regression_weight: loss weights; code_weights: [10] per regression value.
        score_threshold, top_k, nms_iou, max_detections: decoding.
        min_radius, candidates: target assignment (:func:`~radet.modules.targets.assign_targets`).
    """

    def __init__(
        self,
        in_channels: int,
        class_names: Sequence[str],
        branches: Mapping[str, Mapping],
        geometry: BEVGrid,
        hidden_channels: int = 64,
        heatmap_weight: float = 1.0,
        regression_weight: float = 0.25,
        code_weights: Sequence[float] = (1.0,) * 10,
        score_threshold: float = 0.1,
        top_k: int = 500,
        nms_iou: float = 0.2,
        max_detections: int = 500,
        min_radius: int = 1,
        candidates: int = 4,
    ) -> None:
        super().__init__()
        self.class_names = tuple(class_names)
        self.geometry = geometry
        self.branch_specs: dict[str, tuple[int, list[int]]] = {}
        seen: list[str] = []
        for name, spec in branches.items():
            unknown = [c for c in spec["classes"] if c not in self.class_names]
            if unknown:
                raise ValueError(
                    f"head branch '{name}': unknown classes {unknown}; known: {list(self.class_names)}"
                )
            self.branch_specs[name] = (
                int(spec["stride"]),
                [self.class_names.index(c) for c in spec["classes"]],
            )
            seen += list(spec["classes"])
        if len(seen) != len(set(seen)):
            raise ValueError(f"head branches assign a class twice: {seen}")
        self.branches = nn.ModuleDict(
            {
                name: HeadBranch(in_channels, len(ids), hidden_channels)
                for name, (_, ids) in self.branch_specs.items()
            }
        )
        self.strides = sorted({s for s, _ in self.branch_specs.values()})
        self.heatmap_weight, self.regression_weight = heatmap_weight, regression_weight
        self.register_buffer("code_weights", torch.tensor(code_weights, dtype=torch.float32))
        self.score_threshold, self.top_k = score_threshold, top_k
        self.nms_iou, self.max_detections = nms_iou, max_detections
        self.min_radius, self.candidates = min_radius, candidates

    def forward(self, features: Mapping[int, SparseGrid]) -> dict[str, BranchOutput]:
        missing = [s for s in self.strides if s not in features]
        if missing:
            raise ValueError(f"head needs backbone outputs at strides {missing}; got {sorted(features)}")
        return {name: branch(features[self.branch_specs[name][0]]) for name, branch in self.branches.items()}

    def _cells(self, grid: SparseGrid) -> tuple[Tensor, Tensor, float]:
        centres = self.geometry.cell_centres(grid.coords[:, 1:], grid.stride, dtype=torch.float32)
        return centres, grid.coords[:, 0], self.geometry.cell_size * grid.stride

    def _decoding_inputs(self, name: str, out: BranchOutput) -> tuple[Tensor, Tensor, Tensor]:
        """(the branch's global class ids, its regression with log sizes clamped to [-4, 4], its scores)."""
        ids = torch.as_tensor(self.branch_specs[name][1], device=out.heatmap.device)
        regression = out.regression.float().clone()
        size = slice(RegColumn.LOG_W, RegColumn.LOG_H + 1)
        regression[:, size] = regression[:, size].clamp(-4.0, 4.0)
        return ids, regression, torch.sigmoid(out.heatmap.float())

    def loss(
        self, outputs: Mapping[str, BranchOutput], gt_boxes: Tensor, gt_labels: Tensor, gt_mask: Tensor
    ) -> dict[str, Tensor]:
        """{"loss", "heatmap_loss", "regression_loss", "num_positives"} summed over branches."""
        geometry = self.geometry
        point_range = (geometry.x_min, geometry.y_min, geometry.x_max, geometry.y_max)
        heat_total = reg_total = None
        positives = 0
        for name, out in outputs.items():
            centres, batch, cell_size = self._cells(out.grid)
            targets = assign_targets(
                centres,
                batch,
                cell_size,
                gt_boxes,
                gt_labels,
                gt_mask,
                self.branch_specs[name][1],
                point_range,
                self.min_radius,
                self.candidates,
            )
            count = max(int(targets.positive_cells.numel()), 1)
            heat = gaussian_focal_loss(out.heatmap.float(), targets.heatmap) / count
            reg = (
                regression_l1(
                    out.regression[targets.positive_cells].float(), targets.regression, self.code_weights
                )
                / count
            )
            heat_total = heat if heat_total is None else heat_total + heat
            reg_total = reg if reg_total is None else reg_total + reg
            positives += int(targets.positive_cells.numel())
        loss = self.heatmap_weight * heat_total + self.regression_weight * reg_total
        return {
            "loss": loss,
            "heatmap_loss": heat_total.detach(),
            "regression_loss": reg_total.detach(),
            "num_positives": torch.full((), float(positives), device=loss.device),  # a fill: no upload
        }

    @torch.no_grad()
    def decode(self, outputs: Mapping[str, BranchOutput], batch_size: int) -> list[Detections]:
        """Boxes per sample after score threshold, top-K and per-class rotated NMS (in graph mode:
        :meth:`decode_graph`)."""
        if in_graph_mode():
            return self.decode_graph(outputs, batch_size)
        per_sample: list[list[Detections]] = [[] for _ in range(batch_size)]
        for name, out in outputs.items():
            centres, batch, cell_size = self._cells(out.grid)
            ids, regression, scores = self._decoding_inputs(name, out)
            classes = scores.shape[1]
            for b in range(batch_size):
                rows = torch.nonzero(batch == b).flatten()
                flat = scores[rows].flatten()
                k = min(self.top_k, flat.numel())
                # a stable sort, not topk: equal scores (e.g. the empty cells of a dense map) by cell order
                best, order = flat.sort(descending=True, stable=True)
                best, order = best[:k], order[:k]
                keep = best >= self.score_threshold
                best, order = best[keep], order[keep]
                cell = rows[order // classes]
                boxes = decode_box_predictions(regression[cell], centres[cell], cell_size)
                per_sample[b].append(Detections(boxes, best, ids[order % classes]))
        results = []
        for parts in per_sample:
            boxes = torch.cat([p.boxes for p in parts])
            scores = torch.cat([p.scores for p in parts])
            labels = torch.cat([p.labels for p in parts])
            keep = batched_nms_rotated(boxes, scores, labels, self.nms_iou)[: self.max_detections]
            results.append(Detections(boxes[keep], scores[keep], labels[keep]))
        return results

    @torch.no_grad()
    def decode_graph(self, outputs: Mapping[str, BranchOutput], batch_size: int) -> list[Detections]:
        """:meth:`decode` with fixed sizes up to the final selection (graph mode,
        :mod:`radet.modules.graph_mode`).

        Per sample and branch, the ``top_k`` best (cell, class) scores of the sample's cells (slots past
        its cells score -1 and fail the threshold), decoded into boxes; then the fixed-length NMS
        (:func:`~radet.modules.nms.batched_nms_rotated_graph`) over the ``top_k`` slots of every branch and
        the first ``max_detections`` kept. The same detections as :meth:`decode` (both break ties in score
        by cell and class order).
        """
        results = []
        candidates: list[list[tuple[Tensor, Tensor, Tensor]]] = [[] for _ in range(batch_size)]
        for name, out in outputs.items():
            centres, batch, cell_size = self._cells(out.grid)
            ids, regression, scores = self._decoding_inputs(name, out)
            classes = scores.shape[1]
            padding = scores.new_full((self.top_k,), -1.0)
            # a zero row M for the padding slots (a sample without cells has no rows to read)
            regression = torch.cat([regression, regression.new_zeros((1, regression.shape[1]))])
            centres = torch.cat([centres, centres.new_zeros((1, 2))])
            for b in range(batch_size):
                flat = torch.where(batch[:, None] == b, scores, -1.0).flatten()
                best, order = torch.cat([flat, padding]).sort(descending=True, stable=True)
                best, order = best[: self.top_k], order[: self.top_k]
                cell = (order // classes).clamp(max=scores.shape[0])
                boxes = decode_box_predictions(regression[cell], centres[cell], cell_size)
                candidates[b].append((boxes, best, ids[order % classes]))
        for parts in candidates:
            boxes, scores, labels = (torch.cat(column) for column in zip(*parts, strict=True))
            valid = scores >= self.score_threshold
            index = batched_nms_rotated_graph(boxes, scores, labels, valid, self.nms_iou)[
                : self.max_detections
            ]
            results.append(Detections(boxes[index], scores[index], labels[index]))
        return results
