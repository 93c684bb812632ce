"""Predictions as recordings to look at: Foxglove's MCAP schemas (``radet.predict output=mcap``) and a rerun
recording (``output=rerun``).

One message set per frame, on the input's timeline (a recording's frame times; other inputs: frame k at
k x 0.1 s from 0, in input order):

- ``/radet/detections``: ``foxglove.SceneUpdate``, one entity per box (``id`` = its rank in the frame):
  a cube (centre, yaw, size: x = length, y = width, z = height, coloured by class), a velocity arrow from
  the centre (1 s of travel long, absent for a box at rest) and a text ``<class> <score>``;
- ``/radet/points``: ``foxglove.PointCloud``, the model's input points (float32 fields x, y, z, v_r, rcs
  where the model reads them);
- ``/tf``: ``foxglove.FrameTransform`` ``world -> <frame>`` where the frame's pose is known, so a viewer
  can follow the ego in a fixed frame.

``output=rerun`` writes ``detections.rrd`` on the timeline ``time``: ``world/ego`` the frame's pose (a
``Transform3D``, where known), under it ``points`` (``Points3D``, coloured by v_r: blue towards the sensor,
red away, grey at rest, saturated at 10 m/s), ``boxes`` (``Boxes3D``: centres, half sizes, yaw, class ids,
``<class> <score>`` labels) and ``velocity`` (``Arrows3D`` of 1 s of travel), and ``world/ego_path`` the
ego's positions so far (``LineStrips3D``).

Boxes and points are in the frame's reference frame (``frame_id``: ``base_link`` for a recording, ``ego``
for a dataset sample, ``sensor`` for a file). The file is written to a path the caller moves into place, so
a failed run leaves none.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from radet.data.records import matrix_to_quaternion
from radet.errors import MissingExtraError

__all__ = [
    "OUTPUT_FORMATS",
    "FoxgloveRecording",
    "RerunRecording",
    "ViewedFrame",
    "viewer_recording",
]

#: ``output=`` values: the JSON predictions always; these add a recording.
OUTPUT_FORMATS: tuple[str, ...] = ("json", "mcap", "rerun")
#: The file each recording output writes into the run folder.
OUTPUT_FILES: dict[str, str] = {"mcap": "detections.mcap", "rerun": "detections.rrd"}
#: Where frames of an input without times are placed on the timeline.
FRAME_SPACING_NS = 100_000_000
#: Box colours by class index (RGBA, 0-1), cycled.
_PALETTE = (
    (0.12, 0.47, 0.71), (1.0, 0.5, 0.05), (0.17, 0.63, 0.17), (0.84, 0.15, 0.16), (0.58, 0.4, 0.74),
    (0.55, 0.34, 0.29), (0.89, 0.47, 0.76), (0.5, 0.5, 0.5), (0.74, 0.74, 0.13), (0.09, 0.75, 0.81),
)  # fmt: skip


@dataclass(frozen=True)
class ViewedFrame:
    """What a viewer's recording shows of one frame.

    Attributes:
        time_ns: its place on the timeline (ns). frame_id: the name of its reference frame.
        points: float32 ``[N, F]`` the model's input, columns ``columns``, in that frame.
        detections: its :class:`~radet.inference.FrameDetections`, in that frame.
        pose: ``[4, 4]`` the frame's pose in the world frame, or None.
    """

    time_ns: int
    frame_id: str
    points: np.ndarray
    columns: tuple[str, ...]
    detections: Any
    pose: np.ndarray | None


def _pose(messages: Any, x: float, y: float, z: float, yaw: float) -> Any:
    """A Foxglove pose at (x, y, z) turned by ``yaw`` about +z."""
    orientation = messages.Quaternion(x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2))
    return messages.Pose(position=messages.Vector3(x=x, y=y, z=z), orientation=orientation)


class FoxgloveRecording:
    """An MCAP file of Foxglove messages (see the module docstring); ``add`` per frame, then ``close``."""

    def __init__(self, path: Path, class_names: tuple[str, ...]) -> None:
        try:
            import foxglove
            import foxglove.channels as channels
            import foxglove.messages as messages
        except ImportError:
            raise MissingExtraError(
                "output=mcap needs the Foxglove SDK (foxglove-sdk): pip install 'radet[ros]'"
            ) from None
        self.messages, self.class_names = messages, class_names
        self.path = Path(path)
        # Its own context (the SDK's global one may feed other sinks), held: channels close with it.
        self._context = context = foxglove.Context()
        self._writer = foxglove.open_mcap(self.path, allow_overwrite=True, context=context)
        self._scene = channels.SceneUpdateChannel("/radet/detections", context=context)
        self._points = channels.PointCloudChannel("/radet/points", context=context)
        self._tf = channels.FrameTransformChannel("/tf", context=context)

    def add(self, frame: ViewedFrame) -> None:
        """One frame's messages."""
        time_ns, frame_id, points, columns = frame.time_ns, frame.frame_id, frame.points, frame.columns
        detections, pose = frame.detections, frame.pose
        m = self.messages
        stamp = m.Timestamp(time_ns // 1_000_000_000, time_ns % 1_000_000_000)
        entities = []
        for k in range(len(detections)):
            x, y, z = (float(v) for v in detections.centers[k])
            width, length, height = (float(v) for v in detections.sizes[k])
            label = int(detections.labels[k])
            r, g, b = _PALETTE[label % len(_PALETTE)]
            vx, vy = (float(v) for v in detections.velocity[k])
            speed = math.hypot(vx, vy) if math.isfinite(vx) and math.isfinite(vy) else 0.0
            arrows = [
                m.ArrowPrimitive(
                    pose=_pose(m, x, y, z, math.atan2(vy, vx)),
                    shaft_length=speed,
                    shaft_diameter=0.1,
                    head_length=0.4,
                    head_diameter=0.3,
                    color=m.Color(r=r, g=g, b=b, a=1.0),
                )
            ]
            cube = m.CubePrimitive(
                pose=_pose(m, x, y, z, float(detections.yaw[k])),
                size=m.Vector3(x=length, y=width, z=height),
                color=m.Color(r=r, g=g, b=b, a=0.4),
            )
            text = m.TextPrimitive(
                pose=_pose(m, x, y, z + height / 2 + 0.5, 0.0),
                billboard=True,
                font_size=12.0,
                scale_invariant=True,
                color=m.Color(r=1.0, g=1.0, b=1.0, a=1.0),
                text=f"{self.class_names[label]} {float(detections.scores[k]):.2f}",
            )
            entities.append(
                m.SceneEntity(
                    timestamp=stamp,
                    frame_id=frame_id,
                    id=str(k),
                    cubes=[cube],
                    arrows=arrows if speed > 0 else [],
                    texts=[text],
                )
            )
        # Boxes of the last frame are replaced: delete everything, then add this frame's.
        deletions = [m.SceneEntityDeletion(timestamp=stamp, type=m.SceneEntityDeletionType.All)]
        self._scene.log(m.SceneUpdate(deletions=deletions, entities=entities), log_time=time_ns)
        wanted = [c for c in ("x", "y", "z", "v_r", "rcs") if c in columns or c == "z"]
        packed = np.zeros((len(points), len(wanted)), dtype="<f4")
        for j, name in enumerate(wanted):
            if name in columns:
                packed[:, j] = points[:, columns.index(name)]
        fields = [
            m.PackedElementField(name=name, offset=4 * j, type=m.PackedElementFieldNumericType.Float32)
            for j, name in enumerate(wanted)
        ]
        self._points.log(
            m.PointCloud(
                timestamp=stamp,
                frame_id=frame_id,
                pose=m.Pose(position=m.Vector3(), orientation=m.Quaternion(w=1.0)),
                point_stride=4 * len(wanted),
                fields=fields,
                data=packed.tobytes(),
            ),
            log_time=time_ns,
        )
        if pose is not None:
            w, qx, qy, qz = matrix_to_quaternion(np.asarray(pose)[:3, :3]).tolist()
            tx, ty, tz = (float(v) for v in np.asarray(pose)[:3, 3])
            self._tf.log(
                m.FrameTransform(
                    timestamp=stamp,
                    parent_frame_id="world",
                    child_frame_id=frame_id,
                    translation=m.Vector3(x=tx, y=ty, z=tz),
                    rotation=m.Quaternion(x=qx, y=qy, z=qz, w=w),
                ),
                log_time=time_ns,
            )

    def close(self) -> None:
        self._writer.close()


def velocity_colours(v_r: np.ndarray) -> np.ndarray:
    """RGB uint8 [N, 3] of radial velocities (m/s): blue towards the sensor, red away, grey at rest."""
    t = np.clip(np.asarray(v_r, dtype=np.float64) / 10.0, -1.0, 1.0)[:, None]
    grey, red, blue = np.array([150.0, 150, 150]), np.array([220.0, 40, 30]), np.array([30.0, 80, 220])
    return np.where(t >= 0, grey + t * (red - grey), grey - t * (blue - grey)).astype(np.uint8)


class RerunRecording:
    """A rerun ``.rrd`` recording (see the module docstring); ``add`` per frame, then ``close``."""

    def __init__(self, path: Path, class_names: tuple[str, ...]) -> None:
        try:
            import rerun as rr
        except ImportError:
            raise MissingExtraError("output=rerun needs rerun-sdk: pip install 'radet[rerun]'") from None
        self.rr, self.class_names, self.path = rr, class_names, Path(path)
        self._stream = rr.RecordingStream("radet-predict")
        self._stream.save(str(self.path))
        self._path: list[list[float]] = []

    def add(self, frame: ViewedFrame) -> None:
        """One frame's entities."""
        points, columns, detections, pose = frame.points, frame.columns, frame.detections, frame.pose
        time_ns = frame.time_ns
        rr, stream = self.rr, self._stream
        stream.set_time("time", timestamp=np.datetime64(int(time_ns), "ns"))
        if pose is not None:
            w, qx, qy, qz = matrix_to_quaternion(np.asarray(pose)[:3, :3]).tolist()
            translation = np.asarray(pose, dtype=np.float64)[:3, 3]
            stream.log(
                "world/ego",
                rr.Transform3D(translation=translation, quaternion=rr.Quaternion(xyzw=[qx, qy, qz, w])),
            )
            self._path.append(translation.tolist())
            stream.log("world/ego_path", rr.LineStrips3D([self._path]))
        xyz = np.zeros((len(points), 3), dtype=np.float32)
        for j, name in enumerate("xyz"):
            if name in columns:
                xyz[:, j] = points[:, columns.index(name)]
        colours = velocity_colours(points[:, columns.index("v_r")]) if "v_r" in columns else None
        stream.log("world/ego/points", rr.Points3D(xyz, colors=colours))
        sizes = np.asarray(detections.sizes, dtype=np.float32).reshape(-1, 3)
        yaw = np.asarray(detections.yaw, dtype=np.float64)
        quaternions = [
            rr.Quaternion(xyzw=[0.0, 0.0, float(np.sin(a / 2)), float(np.cos(a / 2))]) for a in yaw
        ]
        labels = [
            f"{self.class_names[int(c)]} {float(s):.2f}"
            for c, s in zip(detections.labels, detections.scores, strict=True)
        ]
        stream.log(
            "world/ego/boxes",
            rr.Boxes3D(
                centers=np.asarray(detections.centers, dtype=np.float32).reshape(-1, 3),
                half_sizes=sizes[:, [1, 0, 2]] / 2,  # (length, width, height) / 2 along the box's x, y, z
                quaternions=quaternions,
                class_ids=np.asarray(detections.labels, dtype=np.uint16),
                labels=labels,
            ),
        )
        velocity = np.zeros((len(detections), 3), dtype=np.float32)
        velocity[:, :2] = np.nan_to_num(np.asarray(detections.velocity, dtype=np.float32).reshape(-1, 2))
        stream.log(
            "world/ego/velocity",
            rr.Arrows3D(
                origins=np.asarray(detections.centers, dtype=np.float32).reshape(-1, 3), vectors=velocity
            ),
        )

    def close(self) -> None:
        self._stream.flush()
        if hasattr(self._stream, "disconnect"):
            self._stream.disconnect()


def viewer_recording(
    kind: str, path: Path, class_names: tuple[str, ...]
) -> FoxgloveRecording | RerunRecording:
    """The recording output ``kind`` (``mcap`` or ``rerun``) writing to ``path``."""
    return (FoxgloveRecording if kind == "mcap" else RerunRecording)(path, class_names)
