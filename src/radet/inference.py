"""A trained radet model as a Python object: ``Detector.from_checkpoint(path)(points)``.

::

    from radet import Detector
    det = Detector.from_checkpoint("logs/train/runs/<stamp>/checkpoints/last.ckpt", device="cpu")
    out = det(points, columns=["x", "y", "v_r", "rcs"])  # numpy [N, F]; or a mapping name -> column
    out.centers, out.sizes, out.yaw, out.velocity, out.scores, out.labels, out.class_names

The model is rebuilt from the config the checkpoint stores (the training run's, resolved) and its
weights are loaded with the same checks as ``radet.eval`` (:mod:`radet.checkpoints`); nothing of Hydra's
run machinery or Lightning's Trainer is involved, and a call is plain ``torch`` in eval mode under
``torch.inference_mode``.

Frames are in their own reference frame (metres, m/s, dBsm), with the columns the checkpoint's model
reads (:attr:`Detector.point_features`); a missing or an extra column is a one-line
:class:`~radet.data.frames.FrameError`. Points outside the model's grid are ignored by the renderer, as in
training. :meth:`Detector.sample_frame` builds a frame from a dataset's sample (nuScenes, TruckScenes) with
the training pipeline's aggregation and the checkpoint's data settings (sweeps, state filters, minimum
distance), so a sample token is two calls from its detections.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from radet.data.frames import Frame, FrameSettings, as_frame
from radet.data.registry import dataset_frames
from radet.errors import ConfigError
from radet.models import build_from_checkpoint
from radet.modules.detector import SparseRadarDetector
from radet.streaming import DetectionStream

log = logging.getLogger(__name__)

__all__ = ["Detector", "FrameDetections", "frame_settings_of"]

FrameInput = Frame | Mapping[str, Any] | np.ndarray | torch.Tensor


@dataclass(frozen=True)
class FrameDetections:
    """The detections of one frame, in its reference frame, best score first; K boxes.

    Attributes:
        centers: float32 ``[K, 3]`` box centres x, y, z (m).
        sizes: float32 ``[K, 3]`` width, length, height (m; nuScenes' w, l, h).
        yaw: float32 ``[K]`` heading about +z from +x (rad).
        velocity: float32 ``[K, 2]`` vx, vy (m/s, over ground: the radar's ego-motion compensated velocity).
        scores: float32 ``[K]`` confidences in [0, 1].
        labels: int64 ``[K]`` class indices into the model's class list.
        class_names: the K class names.
        name: the frame's name (sample token, file name) or None.
    """

    centers: np.ndarray
    sizes: np.ndarray
    yaw: np.ndarray
    velocity: np.ndarray
    scores: np.ndarray
    labels: np.ndarray
    class_names: list[str]
    name: str | None = None

    def __len__(self) -> int:
        return len(self.scores)

    @property
    def boxes(self) -> np.ndarray:
        """float32 ``[K, 9]`` (x, y, z, w, l, h, yaw, vx, vy): radet's box layout."""
        return np.concatenate([self.centers, self.sizes, self.yaw[:, None], self.velocity], axis=1)

    def records(self) -> list[dict[str, Any]]:
        """One plain dict per box (JSON-ready): center, size, yaw, velocity, score, label, class_name."""
        return [
            {
                "center": self.centers[k].tolist(),
                "size": self.sizes[k].tolist(),
                "yaw": float(self.yaw[k]),
                "velocity": self.velocity[k].tolist(),
                "score": float(self.scores[k]),
                "label": int(self.labels[k]),
                "class_name": self.class_names[k],
            }
            for k in range(len(self))
        ]


def frame_settings_of(checkpoint: Mapping[str, Any], net: SparseRadarDetector) -> FrameSettings:
    """The data settings a checkpoint's model was trained with (``radet_data``, written by radet.train).

    Older checkpoints store none: the model's point features and grid with the paper's / devkit's
    defaults (7 sweeps, the devkit's state filters, 1 m minimum distance), and a warning says so.
    """
    stored = checkpoint.get("radet_data")
    point_features = tuple(net.renderer.point_features)
    if isinstance(stored, Mapping) and "point_features" in stored:
        settings = FrameSettings.from_dict(stored)
        if settings.point_features != point_features:
            raise ConfigError(
                f"the checkpoint's data settings feed {list(settings.point_features)} but its model reads "
                f"{list(point_features)}"
            )
        return settings
    grid = getattr(net.head, "geometry", None)
    point_range = (
        (grid.x_min, grid.y_min, grid.x_max, grid.y_max) if grid is not None else (-60.0, -60.0, 60.0, 60.0)
    )
    log.warning(
        "the checkpoint stores no data settings (radet_data): frames from files use 7 sweeps, the devkit's "
        "state filters and a 1 m minimum distance"
    )
    return FrameSettings(point_features=point_features, point_range=tuple(float(v) for v in point_range))


class Detector:
    """A trained detector on frames (see the module docstring).

    Args:
        net: the detector (its weights loaded).
        settings: how frames are built for it (:class:`~radet.data.frames.FrameSettings`).
        device: where it runs ("cpu", "cuda", "cuda:1", ...).
        name: the variant's name (e.g. "skpp_dpvcn").
        batch_size: frames per forward pass when a list is given.
    """

    def __init__(
        self,
        net: SparseRadarDetector,
        settings: FrameSettings,
        device: str | torch.device = "cpu",
        name: str = "",
        batch_size: int = 8,
    ) -> None:
        if batch_size < 1:
            raise ConfigError(f"batch_size must be >= 1, got {batch_size}")
        self.device = torch.device(device)
        self.net = net.eval().to(self.device)
        self.settings, self.name, self.batch_size = settings, name or net.name, batch_size
        self.class_names: tuple[str, ...] = tuple(net.head.class_names)

    @classmethod
    def from_checkpoint(
        cls,
        path: str | os.PathLike,
        device: str | torch.device = "cpu",
        overrides: Sequence[str] = (),
        batch_size: int = 8,
    ) -> Detector:
        """The detector a radet training checkpoint holds.

        Args:
            path: a checkpoint of ``radet.train`` (``checkpoints/last.ckpt``).
            device: where the model runs.
            overrides: ``model.*`` overrides applied to the stored config, as on radet.eval's command line
                (e.g. ``["model.head.score_threshold=0.3"]``).
            batch_size: frames per forward pass.

        Raises (one-line messages): FileNotFoundError, ConfigError (unreadable, no stored model config),
        CheckpointMismatchError (another format version, weights that do not fit the stored config).
        """
        net, _, checkpoint = build_from_checkpoint(
            path,
            overrides,
            stored_only=True,  # a Detector needs no Hydra composition: the stored config or nothing
            report=lambda line: log.info("override of the checkpoint's model config: %s", line),
        )
        return cls(net, frame_settings_of(checkpoint, net), device, net.name, batch_size)

    @property
    def point_features(self) -> tuple[str, ...]:
        """The columns the model reads, in this order."""
        return tuple(self.settings.point_features)

    def sample_frame(self, root: str | os.PathLike, sample_token: str, version: str | None = None) -> Frame:
        """The frame of one sample of a dataset root (any registered format: nuScenes, TruckScenes): its
        radars x ``nsweeps`` sweeps aggregated as in training, in the sample's reference frame (with its pose
        and ground truth). ``version``: the table folder, found when the root holds one.

        Raises:
            FileNotFoundError: ``root`` is no dataset root. FrameError: an unknown sample token.
        """
        frames, found = dataset_frames(Path(root), version)
        if frames is None:
            raise FileNotFoundError(f"{root}: no dataset root (no <version>/sample.json)")
        return frames(Path(root), found, self.settings, samples=[sample_token])[0]

    def stream(
        self, max_wait: float = 0.0, nsweeps: int | None = None, sensors: Sequence[str] = ()
    ) -> DetectionStream:
        """A streaming detector on this model: ``stream.add(sweep)`` one radar sweep at a time,
        ``stream.detect(t_ns)`` at any time (:mod:`radet.streaming`). ``max_wait`` (s): how long after ``t`` a
        sweep may be stamped and still be taken (0: causal); ``nsweeps``: sweeps per radar (None: the
        checkpoint's); ``sensors``: the radars in the order their points are concatenated."""
        return DetectionStream(self, self.settings, max_wait=max_wait, nsweeps=nsweeps, sensors=sensors)

    def __call__(
        self, frames: FrameInput | Sequence[FrameInput], columns: Sequence[str] | None = None
    ) -> FrameDetections | list[FrameDetections]:
        """Detections of one frame (a :class:`FrameDetections`) or of a list of frames (a list).

        ``frames``: a :class:`~radet.data.frames.Frame`, a mapping name -> ``[N]`` column, an array /
        tensor ``[N, F]`` with ``columns``, or a list of these (``columns`` then names every array's).
        """
        single = not isinstance(frames, list | tuple)
        items = [frames] if single else list(frames)
        prepared = [
            as_frame(item, columns, name=f"frame {k}" if not isinstance(item, Frame) else None)
            for k, item in enumerate(items)
        ]
        arrays = [frame.select(self.point_features) for frame in prepared]
        results: list[FrameDetections] = []
        for start in range(0, len(arrays), self.batch_size):
            chunk = arrays[start : start + self.batch_size]
            names = [f.name for f in prepared[start : start + self.batch_size]]
            results += self._detect(chunk, names)
        return results[0] if single else results

    @torch.inference_mode()
    def _detect(self, arrays: list[np.ndarray], names: list[str | None]) -> list[FrameDetections]:
        dtype = next(self.net.parameters()).dtype  # float32 as trained; a .double() copy runs in float64
        points = torch.from_numpy(np.concatenate(arrays)).to(self.device, dtype)
        counts = torch.tensor([len(a) for a in arrays])
        batch_index = torch.repeat_interleave(torch.arange(len(arrays)), counts).to(self.device)
        detections = self.net.decode(self.net(points, batch_index, len(arrays)), len(arrays))
        out = []
        for detection, name in zip(detections, names, strict=True):
            boxes = detection.boxes.float().cpu().numpy()
            labels = detection.labels.cpu().numpy().astype(np.int64)
            out.append(
                FrameDetections(
                    centers=boxes[:, 0:3].copy(),
                    sizes=boxes[:, 3:6].copy(),
                    yaw=boxes[:, 6].copy(),
                    velocity=boxes[:, 7:9].copy(),
                    scores=detection.scores.float().cpu().numpy(),
                    labels=labels,
                    class_names=[self.class_names[k] for k in labels.tolist()],
                    name=name,
                )
            )
        return out
