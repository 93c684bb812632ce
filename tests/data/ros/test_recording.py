"""Where a recording's poses and files come from: an odometry topic gives the frames /tf gives, a rosbag2
folder the frames of its MCAP file; what radet cannot read is one line."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("mcap_ros2")

from mcap_ros2.writer import Writer  # noqa: E402

from radet.data.ars408 import RADAR_DTYPE  # noqa: E402
from radet.data.frames import FrameSettings  # noqa: E402
from radet.data.ros.frames import RecordingError, RecordingFrames  # noqa: E402
from radet.data.ros.messages import (  # noqa: E402
    DEFINITIONS,
    ODOMETRY,
    POINT_CLOUD2,
    TF_MESSAGE,
    point_cloud_message,
    time_message,
)

SETTINGS = FrameSettings(point_features=("x", "y", "v_r", "rcs", "dt"), nsweeps=3)


def _drive(path: Path) -> Path:
    """One radar at 10 Hz for 2 s; the ego turning at 0.2 rad/s while driving 8 m/s, as /tf and as /odom."""
    rng = np.random.default_rng(1)
    with open(path, "wb") as stream:
        writer = Writer(stream)
        cloud, tf, odometry = (
            writer.register_msgdef(n, DEFINITIONS[n]) for n in (POINT_CLOUD2, TF_MESSAGE, ODOMETRY)
        )
        static = {
            "header": {"stamp": time_message(0), "frame_id": "base_link"},
            "child_frame_id": "radar",
            "transform": {
                "translation": {"x": 3.0, "y": 0.0, "z": 0.6},
                "rotation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0},
            },
        }
        writer.write_message("/tf_static", tf, {"transforms": [static]}, log_time=0)
        for k in range(23):  # 0 .. 2.2 s every 0.1 s
            time_ns, yaw = k * 100_000_000, 0.2 * k * 0.1
            position = {"x": 8.0 * k * 0.1, "y": 0.4 * k * k * 0.01, "z": 0.0}
            rotation = {"x": 0.0, "y": 0.0, "z": float(np.sin(yaw / 2)), "w": float(np.cos(yaw / 2))}
            header = {"stamp": time_message(time_ns), "frame_id": "odom"}
            writer.write_message(
                "/tf",
                tf,
                {
                    "transforms": [
                        {
                            "header": header,
                            "child_frame_id": "base_link",
                            "transform": {"translation": position, "rotation": rotation},
                        }
                    ]
                },
                log_time=time_ns,
            )
            writer.write_message(
                "/odom",
                odometry,
                {
                    "header": header,
                    "child_frame_id": "base_link",
                    "pose": {
                        "pose": {"position": position, "orientation": rotation},
                        "covariance": [0.0] * 36,
                    },
                    "twist": {
                        "twist": {
                            "linear": {"x": 8.0, "y": 0.0, "z": 0.0},
                            "angular": {"x": 0.0, "y": 0.0, "z": 0.2},
                        },
                        "covariance": [0.0] * 36,
                    },
                },
                log_time=time_ns,
            )
        for k in range(1, 21):  # sweeps 0.1 .. 2.0 s, offset 30 ms from the poses
            time_ns = k * 100_000_000 + 30_000_000
            records = np.zeros(30, dtype=RADAR_DTYPE)
            records["x"], records["y"] = rng.uniform(2, 50, 30), rng.uniform(-20, 20, 30)
            records["vx_comp"], records["rcs"] = rng.normal(0, 4, 30), rng.uniform(-5, 20, 30)
            records["dyn_prop"], records["ambig_state"] = 1, 3
            writer.write_message(
                "/radar/points", cloud, point_cloud_message(records, "radar", time_ns), log_time=time_ns
            )
        writer.finish()
    return path


def _frames(path: Path, **options) -> list:
    frames = RecordingFrames(path, SETTINGS, "nuscenes", rate_hz=4, **options)
    return [frames.next_frame() for _ in range(len(frames))]


def test_an_odometry_topic_gives_the_frames_of_tf(tmp_path: Path) -> None:
    drive = _drive(tmp_path / "drive.mcap")
    by_tf, by_odometry = _frames(drive), _frames(drive, odometry_topic="/odom")
    assert len(by_tf) == len(by_odometry) == 8  # 0.13 .. 2.03 s at 4 Hz
    for a, b in zip(by_tf, by_odometry, strict=True):
        assert a.name == b.name and len(a) > 0
        np.testing.assert_array_equal(a.points, b.points)
        np.testing.assert_array_equal(a.reference_to_global, b.reference_to_global)
    with pytest.raises(
        RecordingError, match="odometry_topic /tf is tf2_msgs/msg/TFMessage, not nav_msgs/msg/Odometry"
    ):
        RecordingFrames(drive, SETTINGS, "nuscenes", odometry_topic="/tf")


def test_a_rosbag2_folder_reads_as_its_mcap_file(tmp_path: Path) -> None:
    bag = tmp_path / "bag"
    bag.mkdir()
    _drive(bag / "bag_0.mcap")
    (bag / "metadata.yaml").write_text(
        "rosbag2_bagfile_information:\n  version: 5\n  storage_identifier: mcap\n"
        "  relative_file_paths:\n    - bag_0.mcap\n"
    )
    for a, b in zip(_frames(bag), _frames(bag / "bag_0.mcap"), strict=True):
        np.testing.assert_array_equal(a.points, b.points)
    (bag / "metadata.yaml").write_text(
        "rosbag2_bagfile_information:\n  storage_identifier: sqlite3\n  relative_file_paths: [bag_0.db3]\n"
    )
    with pytest.raises(
        RecordingError, match="storage 'sqlite3'; radet reads rosbag2 folders of MCAP storage"
    ):
        RecordingFrames(bag, SETTINGS, "nuscenes")
    (tmp_path / "notes.mcap").write_text("not a recording")
    with pytest.raises(RecordingError, match="notes.mcap: not an MCAP file"):
        RecordingFrames(tmp_path / "notes.mcap", SETTINGS, "nuscenes")
