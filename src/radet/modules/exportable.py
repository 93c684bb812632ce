"""The module an exported artifact holds: one radar frame in, its detections and raw head outputs out.

Plain ``torch`` (what ``radet.export`` traces with ``torch.export``): the detector's forward and its
decoding (top-K, score threshold, rotated NMS) in graph mode (:mod:`radet.modules.graph_mode`), so the
traced graph has no host read, and a variable number of points is a dynamic dimension.
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

from radet.modules.detector import SparseRadarDetector
from radet.modules.graph_mode import graph_mode
from radet.modules.heads import BranchOutput, Detections

__all__ = ["DETECTION_OUTPUTS", "ExportableDetector", "flat_outputs"]

#: The first outputs of :meth:`ExportableDetector.forward`, in order.
DETECTION_OUTPUTS = ("boxes", "scores", "labels")


def flat_outputs(
    net: SparseRadarDetector, outputs: dict[str, BranchOutput], detections: Detections
) -> tuple[Tensor, ...]:
    """One frame's detections and raw head outputs as a flat tuple, in the order of
    :attr:`ExportableDetector.output_names`."""
    raw = []
    for name in net.head.branch_specs:
        raw += [outputs[name].grid.coords, outputs[name].heatmap, outputs[name].regression]
    return (detections.boxes, detections.scores, detections.labels, *raw)


class ExportableDetector(nn.Module):
    """``forward(points [N, F] float32) -> tuple`` for one frame (the batch of one sample).

    Outputs, in the order of :attr:`output_names`:

    - ``boxes`` [K, 9] float32 (x, y, z, w, l, h, yaw, vx, vy) in the frame's own reference frame (metres,
      radians, m/s), best score first; ``scores`` [K] float32; ``labels`` [K] int64 into ``class_names``;
    - per head branch ``<branch>.coords`` [M, 3] int64 (batch, i, j) sites at the branch's stride,
      ``<branch>.heatmap`` [M, C_branch] logits, ``<branch>.regression`` [M, 10] (the raw head outputs).

    ``points`` has the columns of ``point_features`` (the checkpoint's), points outside the grid are ignored.
    Called in eager it runs the same graph forms (for a parity check against the eager detector).
    """

    def __init__(self, net: SparseRadarDetector) -> None:
        super().__init__()
        self.net = net.eval()
        self.output_names = DETECTION_OUTPUTS + tuple(
            f"{name}.{part}" for name in net.head.branch_specs for part in ("coords", "heatmap", "regression")
        )

    def forward(self, points: Tensor) -> tuple[Tensor, ...]:
        batch_index = torch.zeros(points.shape[0], dtype=torch.int64, device=points.device)
        with graph_mode():
            outputs = self.net(points, batch_index, 1)
            (detections,) = self.net.decode(outputs, 1)
        return flat_outputs(self.net, outputs, detections)
