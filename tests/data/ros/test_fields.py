"""Field layouts against closed-form kinematics: an ARS 548's range rates, relative to the moving sensor,
compensated with the ego motion from /tf, give each scatterer's radial velocity over ground."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("mcap_ros2")

from mcap_ros2.writer import Writer  # noqa: E402

from radet.data.frames import FrameSettings  # noqa: E402
from radet.data.geometry import pose_matrix, yaw_to_quaternion  # noqa: E402
from radet.data.radar_returns import radial_velocity  # noqa: E402
from radet.data.ros.fields import field_mapping, presets, sweep_records  # noqa: E402
from radet.data.ros.frames import RecordingFrames  # noqa: E402
from radet.data.ros.messages import DEFINITIONS, POINT_CLOUD2, TF_MESSAGE, point_cloud_message, time_message  # noqa: E402
from radet.errors import ConfigError  # noqa: E402

MOUNT_YAW, MOUNT = 0.6, (3.2, 0.8, 0.5)  # the radar on base_link
EGO_SPEED, EGO_YAW = 12.0, 0.3  # m/s along a heading of 0.3 rad in odom
TARGETS = np.array([[30.0, 14.0, 0.4], [55.0, -6.0, 1.0], [20.0, 25.0, 0.0]])  # odom, at t = 0
TARGET_VELOCITY = np.array([[0.0, 0.0, 0.0], [-8.0, 3.0, 0.0], [5.0, 5.0, 0.0]])  # over ground, odom


def _ego(time_s: float) -> np.ndarray:
    heading = np.array([np.cos(EGO_YAW), np.sin(EGO_YAW), 0.0])
    return pose_matrix(EGO_SPEED * time_s * heading, yaw_to_quaternion(EGO_YAW))


def _ars548_recording(path: Path, stamps: list[float]) -> tuple[Path, list[np.ndarray]]:
    """The ARS 548 driver's PointCloudDetection layout (x, y, z, v, r, RCS, azimuth, elevation) of three
    scatterers seen from the moving radar; returns the expected compensated radial velocities per sweep."""
    layout = np.dtype(
        [("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("v", "<f4"), ("r", "<f4"), ("RCS", "i1"),
         ("azimuth", "<f4"), ("elevation", "<f4")]
    )  # fmt: skip
    mount = pose_matrix(MOUNT, yaw_to_quaternion(MOUNT_YAW))
    expected = []
    with open(path, "wb") as stream:
        writer = Writer(stream)
        cloud, tf = (writer.register_msgdef(n, DEFINITIONS[n]) for n in (POINT_CLOUD2, TF_MESSAGE))

        def transform(parent: str, child: str, time_ns: int, matrix: np.ndarray) -> dict:
            from radet.data.records import matrix_to_quaternion

            w, x, y, z = matrix_to_quaternion(matrix[:3, :3]).tolist()
            t = matrix[:3, 3]
            return {
                "header": {"stamp": time_message(time_ns), "frame_id": parent},
                "child_frame_id": child,
                "transform": {
                    "translation": {"x": float(t[0]), "y": float(t[1]), "z": float(t[2])},
                    "rotation": {"x": x, "y": y, "z": z, "w": w},
                },
            }

        writer.write_message(
            "/tf_static", tf, {"transforms": [transform("base_link", "radar", 0, mount)]}, log_time=0
        )
        for k in range(41):  # /tf every 0.1 s over 0 .. 4 s
            time_ns = k * 100_000_000
            writer.write_message(
                "/tf",
                tf,
                {"transforms": [transform("odom", "base_link", time_ns, _ego(k * 0.1))]},
                log_time=time_ns,
            )
        sensor_velocity_world = EGO_SPEED * np.array([np.cos(EGO_YAW), np.sin(EGO_YAW), 0.0])
        for seconds in stamps:
            sensor_to_world = _ego(seconds) @ mount
            world = TARGETS + seconds * TARGET_VELOCITY
            local = (world - sensor_to_world[:3, 3]) @ sensor_to_world[:3, :3]  # in the sensor frame
            line = local / np.linalg.norm(local, axis=1, keepdims=True)
            relative = ((TARGET_VELOCITY - sensor_velocity_world) @ sensor_to_world[:3, :3] * line).sum(
                axis=1
            )
            records = np.zeros(len(local), dtype=layout)
            records["x"], records["y"], records["z"] = local.T
            records["v"], records["r"], records["RCS"] = relative, np.linalg.norm(local, axis=1), 12
            over_ground = (TARGET_VELOCITY @ sensor_to_world[:3, :3] * line).sum(axis=1)
            expected.append(over_ground)
            time_ns = int(round(seconds * 1e9))
            writer.write_message(
                "/radar/points", cloud, point_cloud_message(records, "radar", time_ns), log_time=time_ns
            )
        writer.finish()
    return path, expected


def test_ars548_range_rates_are_compensated_with_the_ego_motion(tmp_path: Path) -> None:
    path, expected = _ars548_recording(tmp_path / "ars548.mcap", [0.5, 1.25, 2.0, 3.5])
    frames = RecordingFrames(path, FrameSettings(point_features=("x", "y", "v_r")), "ars548")
    sweeps = list(frames.sweeps())
    assert len(sweeps) == 4 and frames.state_filter is None  # the layout has no state fields
    for sweep, radial in zip(sweeps, expected, strict=True):
        values = np.stack([sweep.records[f] for f in ("x", "y", "z", "vx_comp", "vy_comp")], axis=1)
        # float32 positions and range rates: a few mm/s of rounding; the static scatterer reads ~0
        np.testing.assert_allclose(radial_velocity(values), radial, atol=2e-5)
        assert abs(radial_velocity(values)[0]) < 2e-5


def test_field_mappings_name_what_they_lack() -> None:
    assert {"nuscenes", "ars548"} <= set(presets())
    with pytest.raises(ConfigError, match="fields=ars409: no such preset"):
        field_mapping("ars409")
    with pytest.raises(ConfigError, match="one velocity"):
        field_mapping({"x": "x", "y": "y", "rcs": "rcs", "v_r": "v", "v_r_rel": "w"})
    with pytest.raises(ConfigError, match="'speed' is not one of radet's record fields"):
        field_mapping({"x": "x", "y": "y", "rcs": "rcs", "speed": "v"})
    with pytest.raises(ConfigError, match="maps no rcs"):
        field_mapping({"x": "x", "y": "y", "v_r": "v"})
    records = np.zeros(3, dtype=[("x", "<f4"), ("y", "<f4"), ("power", "<f4"), ("vrad", "<f4")])
    with pytest.raises(ValueError, match="no field 'rcs'"):
        sweep_records(records, field_mapping({"x": "x", "y": "y", "rcs": "rcs", "v_r": "vrad"}))
