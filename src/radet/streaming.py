"""A streaming detector: one radar sweep in at a time, detections out at any time.

::

    det = Detector.from_checkpoint("last.ckpt")
    stream = det.stream(max_wait=0.04)
    for sweep in sweeps:        # RadarSweep(sensor, time_ns, records, sensor_to_ego, ego_to_world)
        stream.add(sweep)
    detections = stream.detect(t_ns)  # in the ego frame at t_ns (x forward, y left, z up)

A sweep is added once: its returns are filtered, compensated and moved into the world frame as the
training pipeline does it (:mod:`radet.data.sweep_buffer`). ``detect(t)`` re-anchors the last
``nsweeps`` sweeps of each radar to the ego pose at ``t`` with one rigid transform and runs the model: nothing
is read again and no sweep is transformed twice. The frame is the one the batch path builds for a sample at
``t`` (per radar the sweep nearest ``t`` and the N-1 before it, the checkpoint's columns, filters, minimum
distance and grid): ``radet.predict`` on a recording of a dataset gives the boxes of ``radet.predict`` on
the dataset's samples (tests/test_predict_recording.py).

``max_wait`` (s): a sweep stamped up to this long after ``t`` may be taken, so the nearest sweep is found
even when it comes just after ``t``; half the slowest radar's sweep period reproduces the batch selection.
``max_wait=0`` is causal: only sweeps stamped at or before ``t``, so each radar's newest sweep is on average
half a period older than in training (its points are still moved to ``t`` by the ego motion, but moving
objects have moved on: a small extra lag, reported as it is).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from radet.data.frames import Frame, FrameSettings
from radet.data.geometry import invert_pose
from radet.data.sweep_buffer import RadarSweep, SweepBuffer

__all__ = ["DetectionStream", "RadarSweep"]


class DetectionStream:
    """See the module docstring.

    Args:
        detector: a :class:`radet.inference.Detector` (anything that maps a Frame to its detections).
        settings: how the model's frames are built (the checkpoint's :class:`FrameSettings`).
        max_wait: seconds after ``t`` a sweep may be stamped and still be taken (>= 0).
        nsweeps: sweeps per radar (None: the checkpoint's).
        sensors: the radars in the order their points are concatenated (the order of the training data's
            radar channels); radars not named follow in the order first added. The order changes only float
            rounding in the model's sums.
    """

    def __init__(
        self,
        detector: Any,
        settings: FrameSettings,
        max_wait: float = 0.0,
        nsweeps: int | None = None,
        sensors: Sequence[str] = (),
    ) -> None:
        if not max_wait >= 0:
            raise ValueError(f"max_wait must be >= 0 s, got {max_wait}")
        self.detector, self.settings = detector, settings
        self.max_wait_ns = int(round(float(max_wait) * 1e9))
        self.buffer = SweepBuffer(
            nsweeps or settings.nsweeps,
            settings.point_features,
            settings.point_range,
            settings.state_filter,
            settings.min_distance,
            sensors=sensors,
        )

    def add(self, sweep: RadarSweep) -> None:
        """Take one sweep (see :meth:`radet.data.sweep_buffer.SweepBuffer.add`)."""
        self.buffer.add(sweep)

    def frame(self, time_ns: int, ego_to_world: np.ndarray | None = None, name: str | None = None) -> Frame:
        """The model's input at ``time_ns``: a :class:`Frame` in the ego frame at that time, its pose in the
        world frame attached. ``ego_to_world``: the ego pose at ``time_ns`` (None: the pose of the buffered
        sweep stamped nearest ``time_ns``; give the pose where the ego moves between sweeps).

        Raises:
            ValueError: no sweep buffered and no pose given.
        """
        pose = ego_to_world if ego_to_world is not None else self.buffer.ego_pose_near(time_ns)
        if pose is None:
            raise ValueError(f"no sweep buffered and no ego pose given for t = {time_ns * 1e-9:.6f} s")
        pose = np.asarray(pose, dtype=np.float64)
        points = self.buffer.frame(time_ns, invert_pose(pose), self.max_wait_ns)
        return Frame(points, tuple(self.settings.point_features), name, pose)

    def detect(self, time_ns: int, ego_to_world: np.ndarray | None = None, name: str | None = None) -> Any:
        """The detections at ``time_ns``: a :class:`radet.inference.FrameDetections` in the ego frame then."""
        return self.detector(self.frame(time_ns, ego_to_world, name))
