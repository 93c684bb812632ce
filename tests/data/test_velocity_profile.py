"""The velocity-profile fit against closed-form kinematics, numpy's least squares and shapely footprints."""

from __future__ import annotations

import numpy as np
import pytest
from shapely.geometry import Point, Polygon

from radet.data.velocity_profile import VelocityProfileFit, fit_velocities


def _returns(centre, velocity, sensors, azimuth_count=6, dt=0.0, seed=0):
    """Noise-free returns on a rigid object at ``centre`` moving at ``velocity`` (over ground), seen
    by each sensor at a few points spread over the object: v_r = u . v (u the 3-D line of sight)."""
    rng = np.random.default_rng(seed)
    rows = []
    for sensor in sensors:
        for _ in range(azimuth_count):
            point = np.array([*centre[:2], 0.5]) + np.array(
                [*rng.uniform(-1.5, 1.5, 2), rng.uniform(-0.3, 0.3)]
            )
            sight = point - np.asarray(sensor, dtype=float)
            unit = sight / np.linalg.norm(sight)
            rows.append([*point, unit[0] * velocity[0] + unit[1] * velocity[1], dt, *sensor])
    return np.array(rows)


def _columns(rows):
    names = ("x", "y", "z", "v_r", "dt", "sensor_x", "sensor_y", "sensor_z")
    return {name: rows[:, i] for i, name in enumerate(names)}


def _box(x, y, yaw=0.0, w=4.0, length=5.0, velocity=(0.0, 0.0)):
    return np.array([[x, y, 0.5, w, length, 1.5, yaw, *velocity]])


def test_a_rigid_motion_is_recovered_exactly_from_several_azimuths():
    truth = np.array([6.0, -2.5])
    sensors = [(3.4, 0.0, 0.6), (2.5, 0.9, 0.5), (2.5, -0.9, 0.5)]
    rows = _returns((20.0, 7.0), truth, sensors)
    fit = fit_velocities(_box(20.0, 7.0), _columns(rows), VelocityProfileFit(ridge=0.0))
    assert fit.fitted.tolist() == [True]
    assert fit.points.tolist() == [len(rows)]
    np.testing.assert_allclose(fit.velocity[0], truth, atol=1e-9)


def test_the_ridge_solution_equals_numpy_least_squares_on_the_augmented_system():
    truth = np.array([-4.0, 1.0])
    rows = _returns((-15.0, 3.0), truth, [(0.0, 0.0, 0.5)], azimuth_count=5, seed=3)
    rows[:, 3] += np.random.default_rng(1).normal(0, 0.3, len(rows))  # measurement noise
    ridge = 0.1
    fit = fit_velocities(_box(-15.0, 3.0), _columns(rows), VelocityProfileFit(ridge=ridge))
    sight = rows[:, 0:3] - rows[:, 5:8]
    unit = (sight / np.linalg.norm(sight, axis=1, keepdims=True))[:, :2]
    design = np.vstack([unit, np.sqrt(ridge) * np.eye(2)])
    target = np.concatenate([rows[:, 3], np.zeros(2)])
    expected = np.linalg.lstsq(design, target, rcond=None)[0]
    np.testing.assert_allclose(fit.velocity[0], expected, atol=1e-9)


def test_one_azimuth_gives_the_radial_component_only():
    """Returns along one line of sight fix v along it (shrunk by n / (n + ridge)) and nothing across."""
    truth = np.array([4.0, -1.0])
    sensor = np.array([0.0, 0.0, 0.0])
    direction = np.array([1.0, 1.0, 0.0]) / np.sqrt(2)
    rows = []
    for distance in (19.0, 20.0, 21.0):
        point = sensor + distance * direction
        rows.append([*point, direction[:2] @ truth, 0.0, *sensor])
    rows = np.array(rows)
    along = direction[:2] @ truth
    for ridge in (0.0, 0.1):
        box = _box(*(20.0 * direction[:2]), yaw=np.pi / 4)
        fit = fit_velocities(box, _columns(rows), VelocityProfileFit(ridge=ridge))
        expected = along * len(rows) / (len(rows) + ridge)
        np.testing.assert_allclose(fit.velocity[0] @ direction[:2], expected, atol=1e-9)
        np.testing.assert_allclose(fit.velocity[0] @ np.array([-direction[1], direction[0]]), 0.0, atol=1e-9)
        lateral = truth @ np.array([-direction[1], direction[0]])
        assert np.linalg.norm(fit.velocity[0] - truth) >= abs(lateral) - 1e-9  # the lateral part is lost


def test_one_return_gives_its_radial_velocity_and_no_return_keeps_the_box_velocity():
    sensor = (1.0, -1.0, 0.5)
    rows = _returns((10.0, -1.0), (5.0, 0.0), [sensor], azimuth_count=1)
    boxes = np.vstack([_box(10.0, -1.0), _box(-30.0, 30.0, velocity=(1.5, -0.5))])
    fit = fit_velocities(boxes, _columns(rows), VelocityProfileFit(ridge=0.1))
    sight = rows[0, 0:3] - np.asarray(sensor)
    unit = sight / np.linalg.norm(sight)
    np.testing.assert_allclose(fit.velocity[0], rows[0, 3] * unit[:2] / (unit[:2] @ unit[:2]), atol=1e-12)
    assert fit.fitted.tolist() == [True, False]
    assert fit.points.tolist() == [1, 0]
    np.testing.assert_array_equal(fit.velocity[1], [1.5, -0.5])


def test_a_prior_keeps_what_the_returns_do_not_see():
    """One return, a prior p: argmin (u . v - r)^2 + ridge |v - p|^2 = p + u (r - u . p) / (|u|^2 + ridge)
    (closed form); no return: the prior; many azimuths with ridge 0: the exact motion, whatever the prior."""
    sensor = (1.0, -1.0, 0.5)
    rows = _returns((10.0, -1.0), (5.0, 2.0), [sensor], azimuth_count=1)
    prior = np.array([[3.0, -1.0], [1.5, -0.5]])
    boxes = np.vstack([_box(10.0, -1.0, velocity=prior[0]), _box(-30.0, 30.0, velocity=prior[1])])
    unit = (rows[0, 0:3] - np.asarray(sensor)) / np.linalg.norm(rows[0, 0:3] - np.asarray(sensor))
    u = unit[:2]
    for ridge in (0.1, 2.0):
        fit = fit_velocities(boxes, _columns(rows), VelocityProfileFit(ridge=ridge), prior=prior)
        expected = prior[0] + u * (rows[0, 3] - u @ prior[0]) / (u @ u + ridge)
        np.testing.assert_allclose(fit.velocity[0], expected, atol=1e-12)
        np.testing.assert_array_equal(fit.velocity[1], prior[1])
        assert fit.points.tolist() == [1, 0]
    truth = np.array([6.0, -2.5])
    sensors = [(3.4, 0.0, 0.6), (2.5, 0.9, 0.5), (2.5, -0.9, 0.5)]
    many = _returns((20.0, 7.0), truth, sensors)
    exact = fit_velocities(_box(20.0, 7.0), _columns(many), VelocityProfileFit(ridge=0.0), prior=[[9.0, 9.0]])
    np.testing.assert_allclose(exact.velocity[0], truth, atol=1e-9)


def test_old_sweeps_and_returns_outside_the_footprint_are_not_used():
    truth = np.array([2.0, 1.0])
    sensors = [(0.0, 0.0, 0.5), (0.0, 2.0, 0.5)]
    good = _returns((12.0, 4.0), truth, sensors, dt=0.1)
    old = _returns((12.0, 4.0), (-20.0, 9.0), sensors, dt=0.3, seed=5)
    outside = _returns((12.0, 9.0), (-20.0, 9.0), sensors, seed=6)
    rows = np.vstack([good, old, outside])
    fit = fit_velocities(_box(12.0, 4.0), _columns(rows), VelocityProfileFit(max_time_lag=0.25, ridge=0.0))
    assert fit.points.tolist() == [len(good)]
    np.testing.assert_allclose(fit.velocity[0], truth, atol=1e-9)


@pytest.mark.parametrize("margin", [0.0, 0.4])
def test_the_footprint_is_the_rotated_rectangle_as_shapely_draws_it(margin):
    rng = np.random.default_rng(7)
    box = _box(5.0, -3.0, yaw=0.7, w=1.8, length=4.6)[0]
    xy = rng.uniform(-4, 4, (400, 2)) + box[:2]
    rows = np.zeros((len(xy), 8))
    rows[:, 0:2] = xy
    rows[:, 5:7] = (-50.0, 0.0)  # a far sensor: every return has a line of sight
    fit = fit_velocities(box[None], _columns(rows), VelocityProfileFit(margin=margin, ridge=0.0))
    half_l, half_w = box[4] / 2 + margin, box[3] / 2 + margin
    corners = np.array([[half_l, half_w], [-half_l, half_w], [-half_l, -half_w], [half_l, -half_w]])
    turn = np.array([[np.cos(box[6]), -np.sin(box[6])], [np.sin(box[6]), np.cos(box[6])]])
    polygon = Polygon(corners @ turn.T + box[:2])
    expected = sum(polygon.covers(Point(p)) for p in xy)
    assert fit.points.tolist() == [expected]


def test_bad_settings_and_missing_columns_are_named():
    with pytest.raises(ValueError, match="ridge"):
        VelocityProfileFit(ridge=-1.0)
    with pytest.raises(KeyError, match="sensor_x"):
        fit_velocities(
            _box(0, 0), {"x": np.zeros(1), "y": np.zeros(1), "v_r": np.zeros(1), "dt": np.zeros(1)}
        )
