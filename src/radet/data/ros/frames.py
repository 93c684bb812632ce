"""A ROS 2 recording as frames: radar sweeps through a :class:`~radet.data.sweep_buffer.SweepBuffer`,
re-anchored at each frame time (``radet.predict input=drive.mcap``).

Reading, in two passes over the file:

1. the transforms (``/tf_static`` for the extrinsics; ``/tf`` for the ego pose ``odom_frame -> base_frame``,
   REP 105's ``odom`` and ``base_link`` by default, or an ``nav_msgs/Odometry`` topic) and the frame times;
2. the radar topics in the order written: each sweep is mapped to radet's record fields
   (:mod:`radet.data.ros.fields`), given its extrinsics and the ego pose at its stamp, and added to the
   buffer once; a frame at ``t`` is built as soon as every radar has a sweep stamped after ``t + max_wait``
   (or the recording ends), so it holds the sweeps the batch path would take.

Frame times: ``frame_times`` (a text file of times in seconds, one a line, or a topic whose messages' header
stamps are the times), ``rate_hz`` (a fixed rate over the span of the radar sweeps), or every sweep of
``reference_radar`` (default: the first radar topic). Frames are named by their time, ``<sec>.<nanosec>``;
their reference frame is ``base_frame`` at that time, its pose in ``odom_frame`` attached.

Bad input is a :class:`RecordingError` naming the file, topic and time: a radar topic that is not
PointCloud2, a missing field, a frame without a transform at a sweep's or frame's time, a stamp that goes
backwards, a truncated file. With ``on_bad_file=skip`` a bad message (or frame) is skipped and counted in
:attr:`RecordingFrames.skipped` instead, and a truncated file ends the reading where it is damaged.
"""

from __future__ import annotations

import logging
from collections import Counter
from collections.abc import Iterator, Mapping, Sequence
from decimal import Decimal, InvalidOperation
from pathlib import Path
from typing import Any

import numpy as np

from radet.data.frames import Frame, FrameSettings
from radet.data.geometry import invert_pose
from radet.data.ros.fields import (
    FieldError,
    field_mapping,
    has_state_fields,
    needs_sensor_velocity,
    sweep_records,
)
from radet.data.ros.messages import (
    ODOMETRY,
    POINT_CLOUD2,
    TF_MESSAGE,
    PointCloudError,
    point_cloud_records,
    stamp_ns,
)
from radet.data.ros.recording import Recording, RecordingError
from radet.data.ros.tf import TransformError, TransformTree
from radet.data.sweep_buffer import RadarSweep, SweepBuffer, SweepError
from radet.errors import ConfigError

log = logging.getLogger(__name__)

__all__ = ["RecordingError", "RecordingFrames", "frame_name"]


def frame_name(time_ns: int) -> str:
    """``<sec>.<nanosec>`` (nine digits): a frame's name, sortable, exact."""
    return f"{time_ns // 1_000_000_000}.{time_ns % 1_000_000_000:09d}"


def _seconds_to_ns(text: str, where: str) -> int:
    try:
        value = Decimal(text.strip())
    except InvalidOperation:
        raise ConfigError(f"{where}: {text.strip()!r} is not a time in seconds") from None
    return int(value * 1_000_000_000)


class RecordingFrames:
    """The frames of a recording (see the module docstring); iterate in order, each frame once.

    Args:
        path: an MCAP file or a rosbag2 folder.
        settings: the checkpoint's frame settings (columns, sweeps, grid, state filters, minimum distance).
        fields: ``fields=`` (a preset name or a mapping; :func:`radet.data.ros.fields.field_mapping`).
        radar_topics: the PointCloud2 topics of the radars (None: every PointCloud2 topic, in channel order);
            their points are concatenated in this order.
        odom_frame, base_frame: the ego pose is ``odom_frame -> base_frame`` (REP 105).
        odometry_topic: a ``nav_msgs/msg/Odometry`` topic for the ego pose instead of ``/tf``.
        frame_times, rate_hz, reference_radar: when frames are made (at most one of them).
        max_wait: seconds after a frame's time a sweep may be stamped and still be taken.
        on_bad_file: ``error`` (one line) or ``skip`` (counted in :attr:`skipped`).
    """

    def __init__(
        self,
        path: str | Path,
        settings: FrameSettings,
        fields: str | Mapping[str, str],
        radar_topics: Sequence[str] | None = None,
        odom_frame: str = "odom",
        base_frame: str = "base_link",
        odometry_topic: str | None = None,
        frame_times: str | None = None,
        rate_hz: float | None = None,
        reference_radar: str | None = None,
        max_wait: float = 0.05,
        on_bad_file: str = "error",
    ) -> None:
        self.path, self.settings = Path(path), settings
        self.on_bad_file = on_bad_file
        self.skipped: Counter[str] = Counter()
        self._damage_reported = False
        self.odom_frame, self.base_frame = odom_frame, base_frame
        self.mapping = field_mapping(fields)
        self._relative = needs_sensor_velocity(self.mapping)
        self.max_wait_ns = int(round(float(max_wait) * 1e9))
        if self.max_wait_ns < 0:
            raise ConfigError(f"max_wait={max_wait} must be >= 0 s")
        self.recording = Recording(self.path)
        self.radar_topics = self._radar_topics(radar_topics)
        chosen = [
            n
            for n, v in (
                ("frame_times", frame_times),
                ("rate_hz", rate_hz),
                ("reference_radar", reference_radar),
            )
            if v
        ]
        if len(chosen) > 1:
            raise ConfigError(
                f"choose the frame times with one of frame_times=, rate_hz=, reference_radar= (got {chosen})"
            )
        if reference_radar and reference_radar not in self.radar_topics:
            raise ConfigError(
                f"reference_radar={reference_radar} is not one of the radar topics {self.radar_topics}"
            )
        self.state_filter = settings.state_filter if has_state_fields(self.mapping) else None
        if self.state_filter is None:
            log.warning(
                "fields= maps no state fields (%s): the checkpoint's radar state filters are not applied",
                ", ".join(("invalid_state", "dyn_prop", "ambig_state")),
            )
        self.tree, self.times = self._first_pass(
            odometry_topic, frame_times, rate_hz, reference_radar or self.radar_topics[0]
        )
        self.names = [frame_name(t) for t in self.times]
        self._frames: Iterator[Frame | None] | None = None

    # -- pass 1 -------------------------------------------------------------------------------------------

    def _where(self, topic: str, time_ns: int | None = None) -> str:
        return f"{self.path}: {topic}" + (f" at {time_ns * 1e-9:.6f} s" if time_ns is not None else "")

    def _radar_topics(self, wanted: Sequence[str] | None) -> list[str]:
        topics = self.recording.topics
        clouds = [t for t, schema in topics.items() if schema == POINT_CLOUD2]
        if wanted is None:
            if not clouds:
                raise RecordingError(f"{self.path}: no {POINT_CLOUD2} topic (topics: {sorted(topics)})")
            return clouds
        chosen = [str(t) for t in wanted]
        for topic in chosen:
            if topic not in topics:
                raise RecordingError(f"{self.path}: no topic {topic} (PointCloud2 topics: {clouds})")
            if topics[topic] != POINT_CLOUD2:
                raise RecordingError(f"{self.path}: topic {topic} is {topics[topic]}, not {POINT_CLOUD2}")
        if not chosen:
            raise ConfigError("radar_topics=[] is empty: name at least one, or leave it unset")
        return chosen

    def _fail(self, kind: str, line: str) -> None:
        """A bad message: an error, or with on_bad_file=skip a counted, logged skip."""
        if self.on_bad_file == "error":
            raise RecordingError(line)
        self.skipped[kind] += 1
        log.warning("skipped (on_bad_file=skip): %s", line)

    def _messages(self, topics: Sequence[str]) -> Iterator[Any]:
        """The messages of ``topics``; a damaged file ends them (skip: counted once, whichever pass meets it
        first)."""
        yield from self.recording.messages(topics, stop_at_damage=self.on_bad_file == "skip")
        if self.recording.damage is not None and not self._damage_reported:
            self._damage_reported = True
            self._fail("truncated", self.recording.damage)

    def _first_pass(
        self, odometry_topic: str | None, frame_times: str | None, rate_hz: float | None, reference: str
    ) -> tuple[TransformTree, list[int]]:
        """The transform tree and the frame times, from one read of the topics that hold them."""
        if odometry_topic and self.recording.topics.get(odometry_topic) != ODOMETRY:
            found = self.recording.topics.get(odometry_topic, "absent")
            raise RecordingError(f"{self.path}: odometry_topic {odometry_topic} is {found}, not {ODOMETRY}")
        if rate_hz is not None and not rate_hz > 0:
            raise ConfigError(f"rate_hz={rate_hz} must be > 0")
        if frame_times and str(frame_times).startswith("/"):
            time_topics = [str(frame_times)]
            if time_topics[0] not in self.recording.topics:
                raise ConfigError(f"frame_times={frame_times}: no such topic in {self.path}")
        elif frame_times:
            time_topics = []
        else:
            time_topics = self.radar_topics if rate_hz else [reference]
        tf_topics = [t for t in ("/tf_static", "/tf", odometry_topic) if t and t in self.recording.topics]
        tree, stamps = TransformTree(), []
        for message in self._messages(list(dict.fromkeys([*tf_topics, *time_topics]))):
            if message.topic in tf_topics:
                self._add_transforms(tree, message, bool(odometry_topic))
            if message.topic in time_topics:  # a message's header stamp, else its log time
                stamp = getattr(getattr(message.decoded, "header", message.decoded), "stamp", None)
                stamps.append(stamp_ns(stamp) if stamp is not None else message.log_time_ns)
        if frame_times and not time_topics:
            file = Path(str(frame_times)).expanduser()
            if not file.is_file():
                raise FileNotFoundError(f"frame_times file not found: {file}")
            lines = [
                line for line in file.read_text().splitlines() if line.strip() and not line.startswith("#")
            ]
            return tree, sorted({_seconds_to_ns(line, f"{file}") for line in lines})
        if rate_hz and not frame_times:
            period = int(round(1e9 / float(rate_hz)))
            return tree, list(range(min(stamps), max(stamps) + 1, period)) if stamps else []
        return tree, sorted(set(stamps))

    def _add_transforms(self, tree: TransformTree, message: Any, from_odometry: bool) -> None:
        """One /tf_static, /tf or odometry message into the tree (/tf's dynamic edges not with odometry)."""
        if message.schema == ODOMETRY:
            pose, time_ns = message.decoded.pose.pose, stamp_ns(message.decoded.header.stamp)
            q, p = pose.orientation, pose.position
            try:
                tree.add_dynamic(
                    message.decoded.header.frame_id or self.odom_frame,
                    message.decoded.child_frame_id or self.base_frame,
                    time_ns,
                    (p.x, p.y, p.z),
                    (q.w, q.x, q.y, q.z),
                    where=self._where(message.topic, time_ns),
                )
            except TransformError as error:
                self._fail("bad_transform", str(error))
            return
        if message.schema != TF_MESSAGE:
            raise RecordingError(f"{self.path}: topic {message.topic} is {message.schema}, not {TF_MESSAGE}")
        static = message.topic == "/tf_static"
        if not static and from_odometry:
            return
        for item in message.decoded.transforms:
            time_ns, t, q = stamp_ns(item.header.stamp), item.transform.translation, item.transform.rotation
            translation, rotation = (t.x, t.y, t.z), (q.w, q.x, q.y, q.z)
            where = self._where(message.topic, time_ns)
            try:
                if static:
                    tree.add_static(item.header.frame_id, item.child_frame_id, translation, rotation, where)
                else:
                    tree.add_dynamic(
                        item.header.frame_id, item.child_frame_id, time_ns, translation, rotation, where
                    )
            except TransformError as error:
                self._fail("bad_transform", str(error))

    # -- pass 2 -------------------------------------------------------------------------------------------

    def __len__(self) -> int:
        return len(self.times)

    def next_frame(self) -> Frame | None:
        """The next frame in time order (None: that frame was skipped, counted in :attr:`skipped`)."""
        if self._frames is None:
            self._frames = self._iterate()
        return next(self._frames)

    def _sweep(self, message: Any) -> RadarSweep | None:
        time_ns = stamp_ns(message.decoded.header.stamp)
        where = self._where(message.topic, time_ns)
        try:
            frame_id = message.decoded.header.frame_id
            velocity = self._sensor_velocity(frame_id, time_ns) if self._relative else None
            records = sweep_records(point_cloud_records(message.decoded), self.mapping, velocity)
            return RadarSweep(
                message.topic,
                time_ns,
                records,
                self.tree.lookup(self.base_frame, frame_id, time_ns),
                self.tree.lookup(self.odom_frame, self.base_frame, time_ns),
            )
        except PointCloudError as error:
            self._fail("bad_message", f"{where}: {error}")
        except FieldError as error:
            self._fail("missing_field", f"{where}: {error}")
        except TransformError as error:
            self._fail("no_transform", f"{where}: {error}")
        return None

    def _sensor_velocity(self, frame_id: str, time_ns: int, half_step_ns: int = 10_000_000) -> np.ndarray:
        """The sensor's velocity over ground in its own frame at ``time_ns`` (m/s [3]): the central
        difference of its position in ``odom_frame`` over 20 ms (one-sided at the ends of ``/tf``)."""

        def position(t: int) -> np.ndarray | None:
            try:
                return self.tree.lookup(self.odom_frame, frame_id, t)[:3, 3]
            except TransformError:
                return None

        before, after = time_ns - half_step_ns, time_ns + half_step_ns
        early, late = position(before), position(after)
        if early is None:
            early, before = position(time_ns), time_ns
        if late is None:
            late, after = position(time_ns), time_ns
        if early is None or late is None or after == before:
            raise TransformError(
                f"no ego motion around {time_ns * 1e-9:.6f} s to compensate the range rate of {frame_id!r}"
            )
        world = (late - early) / ((after - before) * 1e-9)
        rotation = self.tree.lookup(self.odom_frame, frame_id, time_ns)[:3, :3]
        return rotation.T @ world

    def _frame(self, buffer: SweepBuffer, time_ns: int) -> Frame | None:
        try:
            pose = self.tree.lookup(self.odom_frame, self.base_frame, time_ns)
        except TransformError as error:
            self._fail("no_transform", f"{self.path}: frame {frame_name(time_ns)}: {error}")
            return None
        while True:  # a sweep with non-finite values is dropped by the buffer: build the frame again
            try:
                points = buffer.frame(time_ns, invert_pose(pose), self.max_wait_ns)
                break
            except SweepError as error:
                self._fail("bad_sweep", f"{self.path}: {error}")
        return Frame(points, tuple(self.settings.point_features), frame_name(time_ns), pose)

    def sweeps(self) -> Iterator[RadarSweep]:
        """Every radar sweep of the recording in the order written, mapped to radet's record fields with its
        extrinsics and ego pose (a bad one raises or, with on_bad_file=skip, is counted and left out)."""
        for message in self._messages(self.radar_topics):
            sweep = self._sweep(message)
            if sweep is not None:
                yield sweep

    def ego_pose(self, time_ns: int) -> np.ndarray:
        """The ego pose ``odom_frame -> base_frame`` [4, 4] at ``time_ns`` (TransformError outside /tf)."""
        return self.tree.lookup(self.odom_frame, self.base_frame, time_ns)

    def _iterate(self) -> Iterator[Frame | None]:
        buffer = SweepBuffer(
            self.settings.nsweeps,
            self.settings.point_features,
            self.settings.point_range,
            self.state_filter,
            self.settings.min_distance,
            keep=16,  # radars out of step in the file by up to this many sweeps still give whole frames
            sensors=self.radar_topics,
        )
        latest = dict.fromkeys(self.radar_topics, -1)
        pending = 0  # the next frame to build
        for sweep in self.sweeps():
            try:
                buffer.add(sweep)
            except SweepError as error:
                self._fail("bad_sweep", f"{self.path}: {error}")
                continue
            latest[sweep.sensor] = sweep.time_ns
            ready = min(latest.values())
            while pending < len(self.times) and self.times[pending] + self.max_wait_ns < ready:
                yield self._frame(buffer, self.times[pending])
                pending += 1
        while pending < len(self.times):
            yield self._frame(buffer, self.times[pending])
            pending += 1
