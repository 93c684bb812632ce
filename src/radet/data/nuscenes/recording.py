"""A nuScenes-format scene as a ROS 2 recording (MCAP), and the nuScenes radar field layout of a recording.

``python -m radet.data.nuscenes.recording --root data/synthetic --scene scene-0103 --out drive.mcap``
writes what a vehicle's recorder would hold for the scene:

- ``/radar_front/points`` ... one ``sensor_msgs/msg/PointCloud2`` topic per radar (in the order of
  :data:`~radet.data.nuscenes.index.RADAR_CHANNELS`), every sweep of the scene, its records exactly the PCD
  file's (the nuScenes field names, :data:`FIELDS`), stamped with the sweep's timestamp, ``frame_id`` the
  channel in lower case;
- ``/tf_static``: ``base_link -> radar_*`` from ``calibrated_sensor``;
- ``/tf``: ``odom -> base_link`` at every radar sweep's and LIDAR_TOP keyframe's ``ego_pose`` (the nuScenes
  global frame is the recording's ``odom``);
- ``/keyframes``: a ``std_msgs/msg/Header`` at every sample's LIDAR_TOP keyframe (``frame_times=/keyframes``
  runs predict at the samples).

Log times are the stamps. Read back by ``radet.predict input=drive.mcap fields=nuscenes``, it gives the
boxes ``radet.predict input=<root> samples=...`` gives for the same samples (tests/test_predict_recording.py).
"""

from __future__ import annotations

import argparse
import logging
import os
import tempfile
from pathlib import Path

from radet.data.nuscenes.index import RADAR_CHANNELS, load_table
from radet.data.pcd import read_radar_pcd
from radet.data.ros.messages import (
    DEFINITIONS,
    HEADER,
    POINT_CLOUD2,
    TF_MESSAGE,
    point_cloud_message,
    time_message,
)
from radet.data.ros.recording import require_mcap

log = logging.getLogger(__name__)

#: The nuScenes radar PCD layout (ARS 408 cluster list) as a recording's field mapping: radet's record field
#: -> the message's field. ``fields=nuscenes``. The state fields feed the devkit's state filters.
FIELDS: dict[str, str] = {
    "x": "x",
    "y": "y",
    "z": "z",
    "vx_comp": "vx_comp",
    "vy_comp": "vy_comp",
    "rcs": "rcs",
    "invalid_state": "invalid_state",
    "dyn_prop": "dyn_prop",
    "ambig_state": "ambig_state",
}
ODOM_FRAME, BASE_FRAME, KEYFRAME_TOPIC = "odom", "base_link", "/keyframes"


def radar_topic(channel: str) -> str:
    return f"/{channel.lower()}/points"


def _transform(parent: str, child: str, time_ns: int, translation: list, rotation_wxyz: list) -> dict:
    w, x, y, z = (float(v) for v in rotation_wxyz)
    return {
        "header": {"stamp": time_message(time_ns), "frame_id": parent},
        "child_frame_id": child,
        "transform": {
            "translation": dict(zip("xyz", (float(v) for v in translation), strict=True)),
            "rotation": {"x": x, "y": y, "z": z, "w": w},
        },
    }


def write_recording(
    root: str | Path, version: str, scene: str, out: str | Path, chunk_size: int = 1 << 20
) -> Path:
    """Write scene ``scene`` of the nuScenes-format root as an MCAP file (see the module docstring); written
    to a temporary file beside ``out`` and renamed into place. ``chunk_size``: bytes of messages per
    compressed chunk (MCAP's unit of reading; a damaged file keeps the chunks before the damage).

    Raises:
        KeyError: no such scene. ValueError: a channel whose calibration changes within the scene.
    """
    require_mcap()
    from mcap_ros2.writer import Writer

    root, out = Path(root), Path(out)
    table = root / version
    scenes = {row["name"]: row for row in load_table(table, "scene")}
    if scene not in scenes:
        raise KeyError(f"{table}/scene.json has no scene {scene!r} (scenes: {sorted(scenes)[:5]}...)")
    samples = {
        row["token"]: row
        for row in load_table(table, "sample")
        if row["scene_token"] == scenes[scene]["token"]
    }
    channel_of_sensor = {row["token"]: row["channel"] for row in load_table(table, "sensor")}
    calibrations = {row["token"]: row for row in load_table(table, "calibrated_sensor")}
    poses = {row["token"]: row for row in load_table(table, "ego_pose")}
    rows = [row for row in load_table(table, "sample_data") if row["sample_token"] in samples]
    radar_rows: dict[str, list[dict]] = {channel: [] for channel in RADAR_CHANNELS}
    keyframes, calibration_of = [], {}
    for row in rows:
        channel = channel_of_sensor[calibrations[row["calibrated_sensor_token"]]["sensor_token"]]
        if channel in radar_rows:
            radar_rows[channel].append(row)
            known = calibration_of.setdefault(channel, row["calibrated_sensor_token"])
            if known != row["calibrated_sensor_token"]:
                raise ValueError(f"{table}: the calibration of {channel} changes within {scene}")
        elif channel == "LIDAR_TOP" and row["is_key_frame"]:
            keyframes.append(row)
    ego: dict[int, dict] = {}
    conflicts = 0
    for row in [*keyframes, *(r for channel_rows in radar_rows.values() for r in channel_rows)]:
        pose = poses[row["ego_pose_token"]]
        known = ego.setdefault(int(row["timestamp"]), pose)
        conflicts += known is not pose and (known["translation"], known["rotation"]) != (
            pose["translation"],
            pose["rotation"],
        )
    if conflicts:
        log.warning(
            "%s: %d ego poses share a timestamp with another and differ: the first is written",
            scene,
            conflicts,
        )
    events: list[tuple[int, int, str, dict]] = []  # (time ns, order, topic, message)
    for channel in RADAR_CHANNELS:
        for row in radar_rows[channel]:
            time_ns = int(row["timestamp"]) * 1000
            records = read_radar_pcd(root / row["filename"])
            events.append(
                (time_ns, 2, radar_topic(channel), point_cloud_message(records, channel.lower(), time_ns))
            )
    for stamp, pose in ego.items():
        time_ns = stamp * 1000
        message = {
            "transforms": [_transform(ODOM_FRAME, BASE_FRAME, time_ns, pose["translation"], pose["rotation"])]
        }
        events.append((time_ns, 0, "/tf", message))
    for row in keyframes:
        time_ns = int(row["timestamp"]) * 1000
        events.append((time_ns, 1, KEYFRAME_TOPIC, {"stamp": time_message(time_ns), "frame_id": BASE_FRAME}))
    events.sort(key=lambda e: (e[0], e[1]))
    start = events[0][0] if events else 0
    static = {
        "transforms": [
            _transform(
                BASE_FRAME,
                channel.lower(),
                start,
                calibrations[calibration_of[channel]]["translation"],
                calibrations[calibration_of[channel]]["rotation"],
            )
            for channel in RADAR_CHANNELS
            if channel in calibration_of
        ]
    }
    out.parent.mkdir(parents=True, exist_ok=True)
    handle, temporary = tempfile.mkstemp(dir=out.parent, prefix=out.name, suffix=".partial")
    try:
        with os.fdopen(handle, "wb") as stream:
            writer = Writer(stream, chunk_size=chunk_size)
            schemas = {
                name: writer.register_msgdef(name, DEFINITIONS[name])
                for name in (POINT_CLOUD2, TF_MESSAGE, HEADER)
            }
            writer.write_message("/tf_static", schemas[TF_MESSAGE], static, log_time=start)
            schema_of = {"/tf": TF_MESSAGE, KEYFRAME_TOPIC: HEADER}
            schema_of.update({radar_topic(channel): POINT_CLOUD2 for channel in RADAR_CHANNELS})
            # Each radar's first sweep first, in RADAR_CHANNELS order: the channels are then registered in
            # that order, and a reader's default radar topics (the channel order) concatenate as the batch
            # path does.
            firsts = [
                next(k for k, e in enumerate(events) if e[2] == radar_topic(channel))
                for channel in RADAR_CHANNELS
                if radar_rows[channel]
            ]
            first_set = set(firsts)
            later = [k for k in range(len(events)) if k not in first_set]
            for k in [*firsts, *later]:
                time_ns, _, topic, message = events[k]
                writer.write_message(topic, schemas[schema_of[topic]], message, log_time=time_ns)
            writer.finish()
        os.replace(temporary, out)
    except BaseException:
        Path(temporary).unlink(missing_ok=True)
        raise
    return out


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--root", required=True, help="nuScenes-format root (holds <version>/sample.json)")
    parser.add_argument("--version", default="v1.0-mini")
    parser.add_argument("--scene", required=True, help="scene name, e.g. scene-0103")
    parser.add_argument("--out", required=True, help="the MCAP file to write")
    args = parser.parse_args(argv)
    try:
        path = write_recording(args.root, args.version, args.scene, args.out)
    except (KeyError, ValueError, FileNotFoundError) as error:
        raise SystemExit(f"error: {error.args[0] if error.args else error}") from None
    print(f"wrote {path} ({path.stat().st_size / 1e6:.1f} MB)")


if __name__ == "__main__":
    main()
