"""The last N sweeps of each radar, kept in the world frame and re-anchored to the ego pose of a frame.

What the batch aggregation of a dataset sample does for a dataset sample, done incrementally for a
stream of sweeps (a vehicle's recording, a live sensor):

- :meth:`SweepBuffer.add` takes one :class:`RadarSweep` (its records in the sensor frame, the sensor's
  extrinsics and the ego pose at the sweep's time), applies the training pipeline's state filters and minimum
  distance, computes the compensated radial velocity ``v_r`` in the sensor frame and moves positions,
  velocity vectors and the sensor's origin into the world frame (``sensor -> ego(t_sweep) -> world``), once;
- :meth:`SweepBuffer.frame` picks, per radar, the sweep nearest ``t`` (of those stamped at most
  ``t + max_wait``) and the N-1 before it, and re-anchors them with one rigid transform ``world ->
  ego(t)``: every column of :data:`~radet.data.radar_returns.RETURN_COLUMNS`, cropped to the grid.

The arithmetic is the batch path's: ``sensor -> reference`` there is one float64 matrix, here the product of
two applied one after the other, which differs by rounding of order 1e-16 of the world coordinates (1e-13 m
a kilometre from the world's origin), far below a float32 point's resolution (4e-6 m at 60 m): the float32
points are the same (a value within 1e-13 of zero may differ by that). ``dt`` is ``t - t_sweep`` (s). Radars
are concatenated in the order given (``sensors``), then in the order first added, each newest sweep first,
as the batch path orders its channels.

Causality: with ``max_wait=0`` a frame at ``t`` uses only sweeps stamped at or before ``t`` (what a live
system has at ``t``); the batch path (nuScenes keyframes) takes each radar's sweep nearest ``t``, which can be
up to half a sweep period after it. ``max_wait`` = half the slowest radar's period reproduces that selection,
at the cost of that much latency.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from radet.data.filters import StateFilter
from radet.data.radar_returns import RETURN_COLUMNS, kept_returns, radial_velocity

__all__ = ["RadarSweep", "SweepBuffer", "SweepError"]

#: Record fields a sweep must have (nuScenes' radar PCD names; :mod:`radet.data.ros.fields` maps others).
SWEEP_FIELDS: tuple[str, ...] = ("x", "y", "z", "vx_comp", "vy_comp", "rcs")
#: Record fields the state filters read, when the checkpoint filters on them.
STATE_FIELDS: tuple[str, ...] = ("invalid_state", "dyn_prop", "ambig_state")


class SweepError(ValueError):
    """A sweep that cannot be used (one line naming the sensor and time)."""


@dataclass(frozen=True)
class RadarSweep:
    """One radar sweep as a streaming detector takes it.

    Attributes:
        sensor: the radar's name (a topic, a channel); sweeps of one sensor must come in time order.
        time_ns: the sweep's timestamp, integer nanoseconds.
        records: structured array ``[n]`` in the sensor frame with fields :data:`SWEEP_FIELDS` (m, m/s
            ego-motion compensated velocity vector, dBsm) and, where the state filters apply,
            :data:`STATE_FIELDS`.
        sensor_to_ego: ``[4, 4]`` the sensor's extrinsics (sensor -> ego frame).
        ego_to_world: ``[4, 4]`` the ego pose at ``time_ns`` (ego -> world, e.g. REP 105's odom).
    """

    sensor: str
    time_ns: int
    records: np.ndarray
    sensor_to_ego: np.ndarray
    ego_to_world: np.ndarray


@dataclass
class _WorldSweep:
    """A sweep's points after :meth:`SweepBuffer.add`: world frame, float64, n kept returns."""

    time_ns: int
    position: np.ndarray  # [n, 3] m
    velocity: np.ndarray  # [n, 3] m/s (z = 0 in the sensor frame)
    origin: np.ndarray  # [3] the sensor's position, m
    radial: np.ndarray  # [n] v_r, m/s
    rcs: np.ndarray  # [n] dBsm
    ego_to_world: np.ndarray  # [4, 4]


class SweepBuffer:
    """The last ``max_sweeps`` sweeps per radar (see the module docstring).

    Args:
        max_sweeps: sweeps per radar in a frame (the checkpoint's ``nsweeps``).
        columns: the point columns a frame has, from :data:`~radet.data.radar_returns.RETURN_COLUMNS`.
        point_range: (x_min, y_min, x_max, y_max) crop in the ego frame at ``t`` (m), or None.
        state_filter: the devkit's radar state filters (None: keep every record).
        min_distance: drop returns with |x| < d and |y| < d in the sensor frame (m).
        keep: sweeps kept per radar beyond ``max_sweeps`` (a frame may look up to ``max_wait`` ahead, so
            a sweep newer than the one it takes can already be buffered).
        sensors: the order the radars' points are concatenated in (others follow in the order first added).
    """

    def __init__(
        self,
        max_sweeps: int,
        columns: Sequence[str],
        point_range: tuple[float, float, float, float] | None,
        state_filter: StateFilter | None = None,
        min_distance: float = 0.0,
        keep: int = 2,
        sensors: Sequence[str] = (),
    ) -> None:
        unknown = [c for c in columns if c not in RETURN_COLUMNS]
        if unknown or not columns:
            raise KeyError(f"unknown or no point columns {list(columns)}; choose from {list(RETURN_COLUMNS)}")
        if max_sweeps < 1:
            raise ValueError(f"max_sweeps must be >= 1, got {max_sweeps}")
        self.max_sweeps, self.columns = int(max_sweeps), tuple(columns)
        self.point_range, self.state_filter = point_range, state_filter
        self.min_distance = float(min_distance)
        self._capacity = int(max_sweeps) + int(keep)
        self._sweeps: dict[str, deque[_WorldSweep]] = {s: deque(maxlen=self._capacity) for s in sensors}
        self._evicted: dict[str, int] = {}  # per radar, the stamp of the newest sweep dropped

    @property
    def sensors(self) -> tuple[str, ...]:
        """The radars, in the order their points are concatenated."""
        return tuple(self._sweeps)

    def add(self, sweep: RadarSweep) -> None:
        """Filter, compensate and move one sweep into the world frame; the oldest of its radar drops out.

        Raises:
            SweepError: a missing field, non-finite values, a stamp not after the radar's previous one.
        """
        records, where = sweep.records, f"{sweep.sensor} at {sweep.time_ns * 1e-9:.6f} s"
        names = records.dtype.names or ()
        wanted = SWEEP_FIELDS + (STATE_FIELDS if self.state_filter is not None else ())
        missing = [f for f in wanted if f not in names]
        if missing:
            raise SweepError(f"{where}: the sweep has no field {missing[0]!r} (fields {list(names)})")
        queue = self._sweeps.setdefault(sweep.sensor, deque(maxlen=self._capacity))
        if queue and sweep.time_ns <= queue[-1].time_ns:
            raise SweepError(
                f"{where}: the stamp goes backwards or repeats (the previous sweep of {sweep.sensor} is at "
                f"{queue[-1].time_ns * 1e-9:.6f} s)"
            )
        values = np.stack([records[f] for f in SWEEP_FIELDS], axis=1).astype(np.float64)  # [n, 6]
        if not np.isfinite(values).all():
            raise SweepError(f"{where}: non-finite x, y, z, velocity or rcs values")
        values = values[kept_returns(records.__getitem__, values, self.state_filter, self.min_distance)]
        pose = np.asarray(sweep.ego_to_world, np.float64)
        sensor_to_world = pose @ np.asarray(sweep.sensor_to_ego, np.float64)
        position = values[:, 0:3]
        velocity = np.concatenate([values[:, 3:5], np.zeros((len(values), 1))], axis=1)
        if len(queue) == queue.maxlen:
            self._evicted[sweep.sensor] = queue[0].time_ns
        queue.append(
            _WorldSweep(
                time_ns=int(sweep.time_ns),
                position=position @ sensor_to_world[:3, :3].T + sensor_to_world[:3, 3],
                velocity=velocity @ sensor_to_world[:3, :3].T,
                origin=sensor_to_world[:3, 3].copy(),
                radial=radial_velocity(values),
                rcs=values[:, 5],
                ego_to_world=pose,
            )
        )

    def selection(self, time_ns: int, max_wait_ns: int = 0) -> dict[str, list[int]]:
        """Per radar, the buffered sweeps a frame at ``time_ns`` takes (their stamps, newest first): the one
        nearest ``time_ns`` among those stamped at most ``time_ns + max_wait_ns``, and the N-1 before it."""
        chosen: dict[str, list[int]] = {}
        for sensor, queue in self._sweeps.items():
            times = [s.time_ns for s in queue if s.time_ns <= time_ns + max_wait_ns]
            # the nearest; of two as near, the earlier (as numpy's argmin over sweep times picks)
            nearest = min(range(len(times)), key=lambda k: (abs(times[k] - time_ns), times[k]), default=-1)
            first = nearest - self.max_sweeps + 1
            if first < 0 and sensor in self._evicted:
                raise SweepError(
                    f"{sensor}: a frame at {time_ns * 1e-9:.6f} s needs sweeps the buffer no longer holds "
                    f"(the last dropped is at {self._evicted[sensor] * 1e-9:.6f} s): keep more sweeps (keep=)"
                )
            if times:
                chosen[sensor] = times[max(0, first) : nearest + 1][::-1]
        return chosen

    def frame(self, time_ns: int, world_to_ego: np.ndarray, max_wait_ns: int = 0) -> np.ndarray:
        """The frame at ``time_ns``: float32 points ``[N, len(columns)]`` in the ego frame at that time.

        Args:
            time_ns: the frame's time (integer ns).
            world_to_ego: ``[4, 4]`` the inverse of the ego pose at ``time_ns``.
            max_wait_ns: how far after ``time_ns`` a sweep may be stamped and still be taken.
        """
        chosen = self.selection(time_ns, max_wait_ns)
        parts = [
            sweep
            for sensor, times in chosen.items()
            for sweep in reversed(self._sweeps[sensor])  # newest first, as the batch path orders a channel
            if sweep.time_ns in times
        ]
        return self._anchor(parts, time_ns, np.asarray(world_to_ego, np.float64))

    def _anchor(self, parts: list[_WorldSweep], time_ns: int, world_to_ego: np.ndarray) -> np.ndarray:
        if not parts:
            return np.zeros((0, len(self.columns)), dtype=np.float32)
        counts = [len(s.rcs) for s in parts]
        rotation, translation = world_to_ego[:3, :3], world_to_ego[:3, 3]
        position = np.concatenate([s.position for s in parts]) @ rotation.T + translation
        velocity = np.concatenate([s.velocity for s in parts]) @ rotation.T
        origin = np.repeat(np.stack([s.origin for s in parts]) @ rotation.T + translation, counts, axis=0)
        lags = np.repeat(np.array([(time_ns - s.time_ns) * 1e-9 for s in parts], dtype=np.float64), counts)
        merged = {
            "x": position[:, 0],
            "y": position[:, 1],
            "z": position[:, 2],
            "v_r": np.concatenate([s.radial for s in parts]),
            "rcs": np.concatenate([s.rcs for s in parts]),
            "dt": lags.astype(np.float32).astype(np.float64),  # as the index stores a sweep's lag
            "vx": velocity[:, 0],
            "vy": velocity[:, 1],
            "sensor_x": origin[:, 0],
            "sensor_y": origin[:, 1],
            "sensor_z": origin[:, 2],
        }
        points = np.stack([merged[c] for c in self.columns], axis=1).astype(np.float32)
        if self.point_range is not None:  # on the float32 values, as the batch path crops
            x, y = merged["x"].astype(np.float32), merged["y"].astype(np.float32)
            x_min, y_min, x_max, y_max = self.point_range
            points = points[(x >= x_min) & (x < x_max) & (y >= y_min) & (y < y_max)]
        return points

    def ego_pose_near(self, time_ns: int) -> np.ndarray | None:
        """The ego pose of the buffered sweep stamped nearest ``time_ns`` (None when empty)."""
        sweeps = [s for queue in self._sweeps.values() for s in queue]
        if not sweeps:
            return None
        return min(sweeps, key=lambda s: abs(s.time_ns - time_ns)).ego_to_world
