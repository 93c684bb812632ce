"""The velocity-profile fit: a box's velocity over ground from the Doppler returns on it, with no learning.

A rigid object moving at ``v`` over ground gives each return ``i`` on it the compensated radial velocity
``v_r,i = u_i . v``, ``u_i`` the unit line of sight from the radar that measured the return to the return
(the velocity profile of Kellner et al., "Instantaneous lateral velocity estimation of a vehicle using Doppler
radar", 2013). Returns at two azimuths, from one radar or from several, fix both components of ``v``; radet's
radars see an object from up to five places at once, so a box often has them. Per box, from the returns
inside its footprint (its rotated w x l rectangle, grown by ``margin``) of the sweeps at most
``max_time_lag`` old, :func:`fit_velocities` solves

    min_v  sum_i (u_i . v - v_r,i)^2 + ridge |v|^2      (2 unknowns: vx, vy in the reference frame)

in closed form: ``(U^T U + ridge I) v = U^T v_r``. The ridge keeps the solution finite when the azimuths
are too close (one azimuth: the fit returns the component along that line of sight, shrunk by
``n / (n + ridge)``, and no lateral one; ``ridge=0`` gives the minimum-norm solution, which is that
component unshrunk). A box with one return gets its radial velocity, ``v_r u`` (the minimum-norm
solution), and a box with none keeps the velocity it had (``fitted`` False).

``u_i`` is the xy part of the 3-D unit vector from the sensor's position at its sweep to the return, both
in the reference frame: the xy part of ``u`` is what multiplies ``(vx, vy)`` when the object moves
level, whatever the elevation of the return. Older returns lag a moving object by ``v dt``; the default
0.25 s keeps that under a box length at urban speeds, and the footprint test does not move them.

The columns it reads are :data:`VELOCITY_PROFILE_COLUMNS`; a dataset that offers them (``sensor_x``,
``sensor_y``, ``sensor_z``: the position of the radar that measured each return) can be scored against
the fit by ``radet.eval`` (:mod:`radet.data.velocity_references`).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

__all__ = ["DEFAULT_FIT", "VELOCITY_PROFILE_COLUMNS", "VelocityFit", "VelocityProfileFit", "fit_velocities"]

#: Point columns the fit reads (names of ``radet.data.columns.COLUMN_VOCABULARY``), in this order.
VELOCITY_PROFILE_COLUMNS: tuple[str, ...] = ("x", "y", "z", "v_r", "dt", "sensor_x", "sensor_y", "sensor_z")


@dataclass(frozen=True)
class VelocityProfileFit:
    """Settings of :func:`fit_velocities`.

    Args:
        max_time_lag: only returns of sweeps at most this old (``dt``, s) are used.
        margin: the footprint grows by this much on every side (m).
        ridge: the Tikhonov weight on |v|^2 (m^2/s^2 units of the residual); 0: the minimum-norm solution.
    """

    max_time_lag: float = 0.25
    margin: float = 0.0
    ridge: float = 0.1

    def __post_init__(self) -> None:
        for name in ("max_time_lag", "margin", "ridge"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0):
                raise ValueError(f"velocity profile fit: {name} must be finite and >= 0, got {value}")


#: The reference settings: sweeps within 0.25 s of the keyframe, the returns inside the footprint, ridge 0.1.
DEFAULT_FIT = VelocityProfileFit()


@dataclass(frozen=True)
class VelocityFit:
    """What :func:`fit_velocities` returns for K boxes.

    Args:
        velocity: [K, 2] float64 (vx, vy) over ground, reference frame (m/s): the fit where ``fitted``,
            the box's own velocity elsewhere.
        points: [K] int64, how many returns the fit of each box used.
    """

    velocity: np.ndarray
    points: np.ndarray

    @property
    def fitted(self) -> np.ndarray:
        """[K] bool, the box had at least one return (its velocity is the fit's)."""
        return self.points >= 1


def fit_velocities(
    boxes: np.ndarray,
    columns: Mapping[str, np.ndarray],
    settings: VelocityProfileFit = DEFAULT_FIT,
    prior: np.ndarray | None = None,
) -> VelocityFit:
    """The velocity-profile fit of each box from the returns inside its footprint (module docstring).

    Args:
        boxes: [K, 9] (x, y, z, w, l, h, yaw, vx, vy) in the reference frame (m, rad, m/s); ``l`` lies
            along the heading ``yaw`` (about +z from +x), ``w`` across it.
        columns: [N] arrays of the returns keyed by :data:`VELOCITY_PROFILE_COLUMNS` (``z`` and
            ``sensor_z`` may be absent: 0), reference frame; ``v_r`` the compensated radial velocity
            (m/s, + away from the sensor), ``dt`` the sweep's time lag (s).
        settings: :class:`VelocityProfileFit`.
        prior: [K, 2] velocities (m/s) the ridge pulls each box's fit toward instead of zero, e.g. the
            model's own: minimise sum_i (u_i . v - v_r,i)^2 + ridge |v - prior|^2. With one return the
            radial component is then the measurement's and the tangential one the prior's; with none, the
            prior. None: the reference fit (toward zero, and the minimum-norm solution for one return).

    Returns:
        a :class:`VelocityFit`.
    """
    boxes = np.asarray(boxes, dtype=np.float64).reshape(-1, 9)
    missing = [c for c in VELOCITY_PROFILE_COLUMNS if c not in columns and c not in ("z", "sensor_z")]
    if missing:
        raise KeyError(f"velocity profile fit: the points lack the columns {missing}")
    column = {name: np.asarray(columns[name], dtype=np.float64).reshape(-1) for name in columns}
    count = len(column["x"])
    zeros = np.zeros(count)
    recent = column["dt"] <= settings.max_time_lag
    x, y = column["x"][recent], column["y"][recent]
    sight = np.stack(
        [
            x - column["sensor_x"][recent],
            y - column["sensor_y"][recent],
            column.get("z", zeros)[recent] - column.get("sensor_z", zeros)[recent],
        ],
        axis=1,
    )
    length = np.linalg.norm(sight, axis=1)
    usable = length > 0  # a return at its sensor's origin has no line of sight
    unit = sight[usable, :2] / length[usable, None]  # [n, 2]: the xy part of the 3-D unit line of sight
    radial = column["v_r"][recent][usable]
    x, y = x[usable], y[usable]

    inside = _in_footprints(boxes, x, y, settings.margin).astype(np.float64)  # [K, n]
    points = inside.sum(axis=1)
    # Normal equations of every box at once: A = U^T U (2 x 2), b = U^T v_r over the box's returns.
    a_xx = inside @ (unit[:, 0] ** 2) + settings.ridge
    a_yy = inside @ (unit[:, 1] ** 2) + settings.ridge
    a_xy = inside @ (unit[:, 0] * unit[:, 1])
    b_x = inside @ (unit[:, 0] * radial)
    b_y = inside @ (unit[:, 1] * radial)
    determinant = a_xx * a_yy - a_xy**2
    velocity = boxes[:, 7:9].copy()
    fitted = points >= 1
    well_posed = determinant > 1e-12 * np.maximum(a_xx + a_yy, 1e-12) ** 2
    if prior is not None and settings.ridge > 0:  # the ridge toward the prior: every fitted box is solvable
        prior = np.asarray(prior, dtype=np.float64).reshape(-1, 2)
        b_x = b_x + settings.ridge * prior[:, 0]
        b_y = b_y + settings.ridge * prior[:, 1]
        solvable = fitted & well_posed
    else:
        solvable = (points >= 2) & well_posed
    velocity[solvable, 0] = (a_yy * b_x - a_xy * b_y)[solvable] / determinant[solvable]
    velocity[solvable, 1] = (a_xx * b_y - a_xy * b_x)[solvable] / determinant[solvable]
    # One return, or returns along one line of sight without a ridge: the minimum-norm solution, the
    # radial velocity along the (mean) line of sight: v = (U^T v_r) / trace(U^T U) projected on it.
    degenerate = fitted & ~solvable
    if degenerate.any():
        trace = (a_xx + a_yy - 2 * settings.ridge)[degenerate]
        velocity[degenerate, 0] = b_x[degenerate] / np.maximum(trace, 1e-12)
        velocity[degenerate, 1] = b_y[degenerate] / np.maximum(trace, 1e-12)
    return VelocityFit(velocity=velocity, points=points.astype(np.int64))


def _in_footprints(boxes: np.ndarray, x: np.ndarray, y: np.ndarray, margin: float) -> np.ndarray:
    """[K, n] bool: return j lies in box k's footprint (rotated l x w rectangle grown by ``margin``)."""
    dx = x[None, :] - boxes[:, 0:1]
    dy = y[None, :] - boxes[:, 1:2]
    cos, sin = np.cos(boxes[:, 6:7]), np.sin(boxes[:, 6:7])
    along = cos * dx + sin * dy  # the box frame: along the heading, and across it
    across = -sin * dx + cos * dy
    return (np.abs(along) <= boxes[:, 4:5] / 2 + margin) & (np.abs(across) <= boxes[:, 3:4] / 2 + margin)
