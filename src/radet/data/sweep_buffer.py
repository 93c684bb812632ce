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

import bisect
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from radet.data.filters import StateFilter
from radet.data.radar_returns import RETURN_COLUMNS, concatenated_fields, kept_returns, radial_velocity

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
    """A buffered sweep: its stamp and poses; its records until processed, then its kept returns in the
    world frame."""

    sensor: str
    time_ns: int
    ego_to_world: np.ndarray  # [4, 4]
    sensor_to_world: np.ndarray  # [4, 4]
    records: np.ndarray | None  # the sensor-frame records until processed
    block: np.ndarray | None = None  # [n_kept, 8]: position xyz, velocity xyz (world), v_r, rcs


class SweepBuffer:
    """The last ``max_sweeps`` sweeps per radar (see the module docstring).

    A sweep is checked when added (fields, stamp order) and processed (filters, compensation, transform into
    the world frame) with every other sweep added since the last frame, in one pass at the next frame: a
    stream of small sweeps then costs a few array operations per frame rather than per sweep.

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
        self._sweeps: dict[str, deque[_WorldSweep]] = {}
        self._times: dict[str, deque[int]] = {}  # the stamps of each radar's buffered sweeps, increasing
        for sensor in sensors:
            self._queue(sensor)
        self._evicted: dict[str, int] = {}  # per radar, the stamp of the newest sweep dropped
        self._pending: list[_WorldSweep] = []  # added since the last frame, not yet processed
        self._fields = SWEEP_FIELDS + (STATE_FIELDS if state_filter is not None else ())
        self._checked: dict[int, np.dtype] = {}  # record layouts seen to have the fields, by id

    def _queue(self, sensor: str) -> deque[_WorldSweep]:
        if sensor not in self._sweeps:
            self._sweeps[sensor] = deque(maxlen=self._capacity)
            self._times[sensor] = deque(maxlen=self._capacity)
        return self._sweeps[sensor]

    @property
    def sensors(self) -> tuple[str, ...]:
        """The radars, in the order their points are concatenated."""
        return tuple(self._sweeps)

    def add(self, sweep: RadarSweep) -> None:
        """Take one sweep; the oldest of its radar drops out.

        Raises:
            SweepError: a missing field, a stamp not after the radar's previous one (non-finite values are
            found when the sweep is processed, by the next :meth:`frame`).
        """
        records = sweep.records
        if (
            id(records.dtype) not in self._checked
        ):  # by identity: hashing a structured dtype costs microseconds
            names = records.dtype.names or ()
            missing = [f for f in self._fields if f not in names]
            if missing:
                raise SweepError(
                    f"{sweep.sensor} at {sweep.time_ns * 1e-9:.6f} s: the sweep has no field {missing[0]!r} "
                    f"(fields {list(names)})"
                )
            if len(self._checked) > 64:  # records of new layouts each time: check each, hold none
                self._checked.clear()
            self._checked[id(records.dtype)] = records.dtype  # held, so the id stays its
        queue, times = self._queue(sweep.sensor), self._times[sweep.sensor]
        if times and sweep.time_ns <= times[-1]:
            raise SweepError(
                f"{sweep.sensor} at {sweep.time_ns * 1e-9:.6f} s: the stamp goes backwards or repeats (the "
                f"previous sweep of {sweep.sensor} is at {times[-1] * 1e-9:.6f} s)"
            )
        if len(queue) == queue.maxlen:
            self._evicted[sweep.sensor] = times[0]
        pose = np.asarray(sweep.ego_to_world, np.float64)
        item = _WorldSweep(
            sweep.sensor,
            int(sweep.time_ns),
            pose,
            pose @ np.asarray(sweep.sensor_to_ego, np.float64),
            records,
        )
        queue.append(item)
        times.append(item.time_ns)
        self._pending.append(item)

    def _process(self) -> None:
        """The sweeps added since the last frame, filtered, compensated and moved to the world frame at once.

        Raises:
            SweepError: a sweep with non-finite values (it is dropped from the buffer first, so the next
            frame goes on without it).
        """
        pending = [p for p in self._pending if p.records is not None]
        self._pending.clear()
        if not pending:
            return
        counts = [len(p.records) for p in pending]
        field = concatenated_fields([p.records for p in pending])
        values = np.empty((sum(counts), len(SWEEP_FIELDS)))  # [N, 6] float64
        for k, name in enumerate(SWEEP_FIELDS):
            values[:, k] = field(name)
        if not np.isfinite(values).all():
            bad = np.flatnonzero(~np.isfinite(values).all(axis=1))[0]
            owner = pending[int(np.searchsorted(np.cumsum(counts), bad, side="right"))]
            self._drop(owner)
            for p in pending:
                if p is not owner:
                    self._pending.append(p)
            raise SweepError(
                f"{owner.sensor} at {owner.time_ns * 1e-9:.6f} s: non-finite x, y, z, velocity or rcs values"
            )
        keep = kept_returns(field, values, self.state_filter, self.min_distance)
        # every return transformed, then the kept ones taken: cheaper than selecting the per-return rows
        rows = np.array([p.sensor_to_world[:3] for p in pending]).repeat(counts, axis=0)
        block = np.empty((len(values), 8))
        block[:, 0:3] = np.einsum("nij,nj->ni", rows[:, :, :3], values[:, 0:3]) + rows[:, :, 3]
        block[:, 3:6] = np.einsum("nij,nj->ni", rows[:, :, :2], values[:, 3:5])  # the sensor's vz is 0
        block[:, 6], block[:, 7] = radial_velocity(values), values[:, 5]
        block = block[keep]
        if len(pending) == 1:
            pending[0].block, pending[0].records = block, None
            return
        kept_so_far = np.cumsum(keep)
        start = stop = 0
        for item, count in zip(pending, counts, strict=True):
            stop += count
            end = int(kept_so_far[stop - 1]) if stop else 0
            item.block, item.records, start = block[start:end], None, end

    def _drop(self, item: _WorldSweep) -> None:
        queue, times = self._sweeps[item.sensor], self._times[item.sensor]
        k = next(k for k, other in enumerate(queue) if other is item)
        del queue[k]
        del times[k]

    def selection(self, time_ns: int, max_wait_ns: int = 0) -> dict[str, list[int]]:
        """Per radar, the buffered sweeps a frame at ``time_ns`` takes (their stamps, newest first): the one
        nearest ``time_ns`` among those stamped at most ``time_ns + max_wait_ns``, and the N-1 before it.

        Raises:
            SweepError: the frame needs sweeps the buffer has dropped (``keep`` too small).
        """
        chosen: dict[str, list[int]] = {}
        for sensor, times in self._times.items():
            end = bisect.bisect_right(times, time_ns + max_wait_ns)  # the candidates: times[:end]
            nearest = end - 1
            # the nearest; of two as near, the earlier (as numpy's argmin over sweep times picks)
            if nearest >= 1 and time_ns - times[nearest - 1] <= times[nearest] - time_ns:
                nearest -= 1
            first = nearest - self.max_sweeps + 1
            if first < 0 and sensor in self._evicted:
                raise SweepError(
                    f"{sensor}: a frame at {time_ns * 1e-9:.6f} s needs sweeps the buffer no longer holds "
                    f"(the last dropped is at {self._evicted[sensor] * 1e-9:.6f} s): keep more sweeps (keep=)"
                )
            if nearest >= 0:
                chosen[sensor] = [times[k] for k in range(nearest, max(0, first) - 1, -1)]
        return chosen

    def frame(self, time_ns: int, world_to_ego: np.ndarray, max_wait_ns: int = 0) -> np.ndarray:
        """The frame at ``time_ns``: float32 points ``[N, len(columns)]`` in the ego frame at that time.

        Args:
            time_ns: the frame's time (integer ns).
            world_to_ego: ``[4, 4]`` the inverse of the ego pose at ``time_ns``.
            max_wait_ns: how far after ``time_ns`` a sweep may be stamped and still be taken.

        Raises:
            SweepError: a sweep added since the last frame has non-finite values (dropped: the next call
            builds the frame without it), or the frame needs sweeps the buffer dropped.
        """
        self._process()
        chosen = self.selection(time_ns, max_wait_ns)
        parts = []
        for sensor, stamps in chosen.items():
            queue, times = self._sweeps[sensor], self._times[sensor]
            newest = bisect.bisect_left(times, stamps[0])
            parts += [queue[k] for k in range(newest, newest - len(stamps), -1)]  # newest first, as a channel
        return self._anchor(parts, time_ns, np.asarray(world_to_ego, np.float64))

    def _anchor(self, parts: list[_WorldSweep], time_ns: int, world_to_ego: np.ndarray) -> np.ndarray:
        if not parts:
            return np.zeros((0, len(self.columns)), dtype=np.float32)
        block = np.concatenate([s.block for s in parts])
        rotation, translation = world_to_ego[:3, :3], world_to_ego[:3, 3]
        wanted = set(self.columns)
        merged: dict[str, np.ndarray] = {"v_r": block[:, 6], "rcs": block[:, 7]}
        position = block[:, 0:3] @ rotation.T + translation
        merged.update(x=position[:, 0], y=position[:, 1], z=position[:, 2])
        if wanted & {"vx", "vy"}:
            velocity = block[:, 3:6] @ rotation[:2].T
            merged.update(vx=velocity[:, 0], vy=velocity[:, 1])
        if wanted & {"sensor_x", "sensor_y", "sensor_z", "dt"}:
            counts = [len(s.block) for s in parts]
        if wanted & {"sensor_x", "sensor_y", "sensor_z"}:
            origins = np.stack([s.sensor_to_world[:3, 3] for s in parts]) @ rotation.T + translation
            origin = np.repeat(origins, counts, axis=0)
            merged.update(sensor_x=origin[:, 0], sensor_y=origin[:, 1], sensor_z=origin[:, 2])
        if "dt" in wanted:  # float32 as the index stores a sweep's lag
            lags = np.array([(time_ns - s.time_ns) * 1e-9 for s in parts], dtype=np.float32)
            merged["dt"] = np.repeat(lags, counts)
        points = np.empty((len(block), len(self.columns)), dtype=np.float32)
        for k, name in enumerate(self.columns):
            points[:, k] = merged[name]
        if self.point_range is not None:  # on the float32 values, as the batch path crops
            x, y = (
                points[:, self.columns.index(c)] if c in wanted else position[:, k].astype(np.float32)
                for k, c in enumerate("xy")
            )
            x_min, y_min, x_max, y_max = self.point_range
            points = points[(x >= x_min) & (x < x_max) & (y >= y_min) & (y < y_max)]
        return points

    def ego_pose_near(self, time_ns: int) -> np.ndarray | None:
        """The ego pose of the buffered sweep stamped nearest ``time_ns`` (None when empty)."""
        sweeps = [s for queue in self._sweeps.values() for s in queue]
        if not sweeps:
            return None
        return min(sweeps, key=lambda s: abs(s.time_ns - time_ns)).ego_to_world
