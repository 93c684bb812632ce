"""Training-time transforms of one sample: RCS noise and global augmentations.

Each transform takes and returns the sample dict of :class:`~radet.data.dataset.NuScenesRadarDataset`
(``points`` [N, F] with column names ``point_features``, ``gt_boxes`` [M, 9]) and a numpy
``Generator``; they never modify their input in place. Geometric augmentations act on points,
velocity vectors and boxes alike, in the reference frame:

- flip about the x axis (y -> -y): y, vy and yaw change sign;
- rotation about z by an angle: x, y, vx, vy and the box centre/velocity rotate, yaw shifts;
- scaling by a factor: x, y, z and box sizes scale (velocities and v_r, being measured Doppler,
  are left unscaled).

v_r is invariant under all three (it is a speed along the line of sight).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def _columns(sample: dict, *names: str) -> list[int | None]:
    features = list(sample["point_features"])
    return [features.index(n) if n in features else None for n in names]


@dataclass
class RCSNoise:
    """Add N(0, std) dBsm to the RCS of every point (the paper: std 0.7)."""

    std: float = 0.7

    def __call__(self, sample: dict, rng: np.random.Generator) -> dict:
        (rcs,) = _columns(sample, "rcs")
        if rcs is None or self.std <= 0:
            return sample
        points = sample["points"].copy()
        points[:, rcs] += rng.normal(0.0, self.std, len(points)).astype(np.float32)
        return {**sample, "points": points}


@dataclass
class GlobalAugment:
    """Random flip (probability ``flip_probability``), rotation (uniform in +-``max_rotation`` rad)
    and scaling (uniform in ``scale_range``), consistent on points, velocities and boxes."""

    flip_probability: float = 0.5
    max_rotation: float = np.pi / 4
    scale_range: tuple[float, float] = (0.95, 1.05)

    def __call__(self, sample: dict, rng: np.random.Generator) -> dict:
        points, boxes = sample["points"].copy(), sample["gt_boxes"].copy()
        x, y, z, vx, vy = _columns(sample, "x", "y", "z", "vx", "vy")
        if rng.random() < self.flip_probability:
            points[:, y] *= -1
            if vy is not None:
                points[:, vy] *= -1
            boxes[:, 1] *= -1
            boxes[:, 8] *= -1
            boxes[:, 6] *= -1
        angle = rng.uniform(-self.max_rotation, self.max_rotation)
        rotation = np.array(
            [[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]], dtype=np.float32
        )
        points[:, [x, y]] = points[:, [x, y]] @ rotation.T
        if vx is not None and vy is not None:
            points[:, [vx, vy]] = points[:, [vx, vy]] @ rotation.T
        boxes[:, 0:2] = boxes[:, 0:2] @ rotation.T
        boxes[:, 7:9] = boxes[:, 7:9] @ rotation.T
        boxes[:, 6] = (boxes[:, 6] + angle + np.pi) % (2 * np.pi) - np.pi
        scale = rng.uniform(*self.scale_range)
        for column in (x, y, z):
            if column is not None:
                points[:, column] *= scale
        boxes[:, 0:6] *= scale
        return {**sample, "points": points, "gt_boxes": boxes}
