"""The detector: points -> renderer -> sparse grid -> backbone -> {stride: grid} -> heads -> boxes.

Plain ``torch.nn``; the six paper variants differ only in the renderer (SPP / SKPBEV / SKPP) and
the backbone block (SSC / DPVC), chosen by Hydra config (``conf/model``).
"""

from __future__ import annotations

from torch import Tensor, nn

from radet.modules.heads import BranchOutput, Detections, SparseCenterHead


class SparseRadarDetector(nn.Module):
    """Renderer + backbone + head.

    ``forward(points [N, F], batch_index [N], batch_size)`` returns the head's raw outputs;
    ``loss(outputs, gt_boxes, gt_labels, gt_mask)`` the training losses and
    ``decode(outputs, batch_size)`` the boxes per sample (reference frame).
    """

    def __init__(
        self, renderer: nn.Module, backbone: nn.Module, head: SparseCenterHead, name: str = ""
    ) -> None:
        super().__init__()
        self.renderer, self.backbone, self.head = renderer, backbone, head
        self.name = name  # the variant, e.g. "skpp_dpvcn" (for logs and reports)

    def forward(self, points: Tensor, batch_index: Tensor, batch_size: int) -> dict[str, BranchOutput]:
        grid = self.renderer(points, batch_index, batch_size)
        return self.head(self.backbone(grid))

    def loss(
        self, outputs: dict[str, BranchOutput], gt_boxes: Tensor, gt_labels: Tensor, gt_mask: Tensor
    ) -> dict[str, Tensor]:
        return self.head.loss(outputs, gt_boxes, gt_labels, gt_mask)

    def decode(self, outputs: dict[str, BranchOutput], batch_size: int) -> list[Detections]:
        return self.head.decode(outputs, batch_size)
