"""The streaming aggregation against the batch one (aggregate_sweeps on the composed transforms) and against
closed-form kinematics: a static scatterer seen from a moving ego lands where the ego at t sees it."""

from __future__ import annotations

import numpy as np
import pytest

from radet.data.ars408 import RADAR_DTYPE
from radet.data.filters import StateFilter
from radet.data.geometry import invert_pose, pose_matrix, yaw_to_quaternion
from radet.data.radar_returns import RETURN_COLUMNS as POINT_COLUMNS
from radet.data.radar_returns import aggregate_sweeps
from radet.data.sweep_buffer import RadarSweep, SweepBuffer, SweepError

PERIOD_NS = 76_923_077  # a 13 Hz radar


def _records(rng: np.random.Generator, count: int) -> np.ndarray:
    records = np.zeros(count, dtype=RADAR_DTYPE)
    records["x"], records["y"] = rng.uniform(-40, 40, count), rng.uniform(-40, 40, count)
    records["z"] = rng.uniform(-1, 1, count)
    records["vx_comp"], records["vy_comp"] = rng.normal(0, 5, count), rng.normal(0, 5, count)
    records["rcs"] = rng.uniform(-10, 30, count)
    records["dyn_prop"] = rng.integers(0, 8, count)
    records["invalid_state"] = rng.choice([0, 0, 0, 1], count)
    records["ambig_state"] = rng.choice([3, 3, 2], count)
    return records


def _ego_pose(time_ns: int) -> np.ndarray:
    """The ego driving a circle of 80 m radius at 12 m/s, 1.5 km from the world's origin."""
    seconds = time_ns * 1e-9
    heading = 12.0 / 80.0 * seconds
    position = [1500 + 80 * np.sin(heading), 800 - 80 * np.cos(heading) + 80, 0.3]
    return pose_matrix(position, yaw_to_quaternion(heading))


# Mounts as calibrations give them (no offset a float32 coordinate adds to exactly: an exact float64 sum can
# fall on a float32 rounding tie, which the last bit of either path's rounding breaks either way).
SENSORS = {
    "front": pose_matrix([3.412, 0.013, 0.471], yaw_to_quaternion(0.0021)),
    "left": pose_matrix([2.422, 0.803, 0.537], yaw_to_quaternion(1.5431)),
    "back": pose_matrix([-0.562, -0.018, 0.498], yaw_to_quaternion(3.1267)),
}


def _sweeps(rng: np.random.Generator, per_sensor: int) -> list[RadarSweep]:
    out = []
    for k, (name, extrinsics) in enumerate(SENSORS.items()):
        start = 1_532_402_927_000_000_000 + k * 21_000_000
        for j in range(per_sensor):
            time_ns = start + j * PERIOD_NS
            out.append(RadarSweep(name, time_ns, _records(rng, 40), extrinsics, _ego_pose(time_ns)))
    return sorted(out, key=lambda s: s.time_ns)


def test_a_frame_equals_the_batch_aggregation_of_the_same_sweeps() -> None:
    rng = np.random.default_rng(0)
    sweeps = _sweeps(rng, 12)
    state, nsweeps = StateFilter(), 5
    buffer = SweepBuffer(
        nsweeps, POINT_COLUMNS, (-60.0, -60.0, 60.0, 60.0), state, 1.0, keep=4, sensors=list(SENSORS)
    )
    for sweep in sweeps:
        buffer.add(sweep)
    time_ns = sweeps[-1].time_ns - 3 * PERIOD_NS + 5_000_000
    max_wait = PERIOD_NS // 2
    reference_to_global = _ego_pose(time_ns)
    frame = buffer.frame(time_ns, invert_pose(reference_to_global), max_wait)
    # The batch path: per radar the sweep nearest t and the nsweeps - 1 before, newest first, each with the
    # composed float64 transform sensor -> ego(t_sweep) -> global -> ego(t), as the index builds it.
    batch = []
    for name in SENSORS:
        own = [s for s in sweeps if s.sensor == name]
        nearest = int(np.argmin([abs(s.time_ns - time_ns) for s in own]))
        for sweep in own[max(0, nearest - nsweeps + 1) : nearest + 1][::-1]:
            transform = invert_pose(reference_to_global) @ sweep.ego_to_world @ sweep.sensor_to_ego
            lag = np.float32(1e-9 * (time_ns - sweep.time_ns))
            batch.append((sweep.records, transform, float(lag)))
    expected = aggregate_sweeps(batch, POINT_COLUMNS, (-60.0, -60.0, 60.0, 60.0), state, 1.0)
    assert frame.shape == expected.shape and len(frame) > 200
    # The same float32 points: the world frame 1.5 km out costs rounding of 1e-13 m, visible only near zero.
    np.testing.assert_allclose(frame, expected, rtol=0, atol=1e-9)
    assert (frame == expected).mean() > 0.999


def test_a_static_scatterer_lands_where_the_ego_at_t_sees_it() -> None:
    """Closed form: a point fixed in the world, seen by every sweep, is re-anchored to one place."""
    world_point = np.array([1520.0, 830.0, 0.8])
    buffer = SweepBuffer(7, ("x", "y", "z", "dt", "vx", "vy"), None)
    times = [1_000_000_000 + j * PERIOD_NS for j in range(7)]
    for time_ns in times:
        sensor_to_world = _ego_pose(time_ns) @ SENSORS["left"]
        local = invert_pose(sensor_to_world)[:3, :3] @ world_point + invert_pose(sensor_to_world)[:3, 3]
        records = np.zeros(1, dtype=RADAR_DTYPE)
        records["x"], records["y"], records["z"] = local
        world_velocity = np.array([3.0, -4.0, 0.0])  # its velocity over ground, in the world frame
        records["vx_comp"], records["vy_comp"] = (sensor_to_world[:3, :3].T @ world_velocity)[:2]
        buffer.add(RadarSweep("left", time_ns, records, SENSORS["left"], _ego_pose(time_ns)))
    t = times[-1]
    world_to_ego = invert_pose(_ego_pose(t))
    frame = buffer.frame(t, world_to_ego)
    seen = world_to_ego[:3, :3] @ world_point + world_to_ego[:3, 3]
    np.testing.assert_allclose(frame[:, 0:3], np.tile(seen, (7, 1)), atol=1e-4)
    np.testing.assert_allclose(frame[:, 3], [(t - s) * 1e-9 for s in times[::-1]], atol=1e-7)
    velocity = world_to_ego[:3, :3] @ np.array([3.0, -4.0, 0.0])
    np.testing.assert_allclose(frame[:, 4:6], np.tile(velocity[:2], (7, 1)), atol=1e-5)


def test_selection_takes_the_nearest_sweep_or_only_the_past_when_causal() -> None:
    buffer = SweepBuffer(3, ("x",), None)
    times = [j * 100 for j in range(1, 6)]  # 100 .. 500 ns: all of them buffered (3 + keep 2)
    for time_ns in times:
        records = np.zeros(1, dtype=RADAR_DTYPE)
        buffer.add(RadarSweep("r", time_ns, records, np.eye(4), np.eye(4)))
    assert buffer.selection(460, max_wait_ns=50)["r"] == [500, 400, 300]  # nearest, just after t
    assert buffer.selection(460, max_wait_ns=0)["r"] == [400, 300, 200]  # causal: at or before t
    assert buffer.selection(150)["r"] == [100]  # the start: fewer sweeps exist
    assert buffer.selection(450, max_wait_ns=100)["r"] == [400, 300, 200]  # a tie: the earlier


def test_bad_sweeps_are_one_line_errors() -> None:
    buffer = SweepBuffer(3, ("x",), None, StateFilter())
    good = np.zeros(2, dtype=RADAR_DTYPE)
    buffer.add(RadarSweep("front", 2_000_000_000, good, np.eye(4), np.eye(4)))
    with pytest.raises(SweepError, match=r"^front at 1\.000000 s: the stamp goes backwards"):
        buffer.add(RadarSweep("front", 1_000_000_000, good, np.eye(4), np.eye(4)))
    lacking = np.zeros(2, dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("rcs", "<f4")])
    with pytest.raises(SweepError, match="no field 'vx_comp'"):
        buffer.add(RadarSweep("front", 3_000_000_000, lacking, np.eye(4), np.eye(4)))
    short = SweepBuffer(3, ("x",), None, keep=0)
    for j in range(1, 6):
        short.add(RadarSweep("r", j * 100, good, np.eye(4), np.eye(4)))
    with pytest.raises(SweepError, match="no longer holds"):
        short.frame(150, np.eye(4))
