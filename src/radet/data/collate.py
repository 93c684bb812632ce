"""Batching: points of all samples concatenated with a batch index, ground truth padded with a mask."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch


@dataclass
class RadarBatch:
    """A collated batch of B samples.

    Attributes:
        points: float32 [sum N, F], columns named by ``point_features`` (reference frame of each sample).
        batch_index: int64 [sum N], the sample (0..B-1) of each point.
        gt_boxes: float32 [B, M_max, 9] (x, y, z, w, l, h, yaw, vx, vy), zero where padded.
        gt_labels: int64 [B, M_max], -1 where padded.
        gt_mask: bool [B, M_max], True for real boxes.
        sample_tokens: the B sample tokens; indices: int64 [B] dataset indices.
        point_features: the F column names.
    """

    points: torch.Tensor
    batch_index: torch.Tensor
    gt_boxes: torch.Tensor
    gt_labels: torch.Tensor
    gt_mask: torch.Tensor
    sample_tokens: list[str]
    indices: torch.Tensor
    point_features: tuple[str, ...]

    @property
    def batch_size(self) -> int:
        return len(self.sample_tokens)

    def to(self, device: torch.device | str, non_blocking: bool = False) -> RadarBatch:
        """The batch with every tensor moved to ``device``."""
        moved = {name: getattr(self, name) for name in self.__dataclass_fields__}
        for name, value in moved.items():
            if isinstance(value, torch.Tensor):
                moved[name] = value.to(device, non_blocking=non_blocking)
        return RadarBatch(**moved)

    def pin_memory(self) -> RadarBatch:
        """Used by DataLoader(pin_memory=True)."""
        pinned = {name: getattr(self, name) for name in self.__dataclass_fields__}
        for name, value in pinned.items():
            if isinstance(value, torch.Tensor):
                pinned[name] = value.pin_memory()
        return RadarBatch(**pinned)


def collate_samples(samples: Sequence[dict | None]) -> RadarBatch:
    """Collate dataset samples; ``None`` entries (skipped samples) are dropped.

    If every sample was skipped the batch has B = 0 (no points, no boxes); training steps skip it.
    """
    kept = [s for s in samples if s is not None]
    features = tuple(kept[0]["point_features"]) if kept else ()
    for sample in kept:
        if tuple(sample["point_features"]) != features:
            raise ValueError(
                f"samples with different point_features in one batch: {features} vs "
                f"{tuple(sample['point_features'])}"
            )
    count = len(kept)
    most = max((len(s["gt_boxes"]) for s in kept), default=0)
    boxes = np.zeros((count, most, 9), dtype=np.float32)
    labels = np.full((count, most), -1, dtype=np.int64)
    mask = np.zeros((count, most), dtype=bool)
    for b, sample in enumerate(kept):
        m = len(sample["gt_boxes"])
        boxes[b, :m], labels[b, :m], mask[b, :m] = sample["gt_boxes"], sample["gt_labels"], True
    points = [torch.from_numpy(np.ascontiguousarray(s["points"], dtype=np.float32)) for s in kept]
    return RadarBatch(
        points=torch.cat(points) if points else torch.zeros((0, len(features))),
        batch_index=torch.cat([torch.full((len(p),), b, dtype=torch.int64) for b, p in enumerate(points)])
        if points
        else torch.zeros(0, dtype=torch.int64),
        gt_boxes=torch.from_numpy(boxes),
        gt_labels=torch.from_numpy(labels),
        gt_mask=torch.from_numpy(mask),
        sample_tokens=[s["sample_token"] for s in kept],
        indices=torch.tensor([s["index"] for s in kept], dtype=torch.int64),
        point_features=features,
    )
