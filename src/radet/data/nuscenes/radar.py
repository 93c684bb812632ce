"""Radar files -> points in the reference frame: the PCD reader, the devkit's state filters, aggregation.

The reference frame of a sample is the ego frame at the timestamp of its LIDAR_TOP keyframe
(x forward, y left, z up, metres). For every sweep s of every radar the index holds the
4x4 transform ``sensor -> ego(t_s) -> global -> ego(t_ref)``; positions go through all of it and
the velocity vectors (vx_comp, vy_comp) through its rotation (the devkit's
``from_file_multisweep`` transforms positions only). The ego-motion compensated radial velocity
is computed in the sensor frame, v_r = (x vx_comp + y vy_comp) / sqrt(x^2 + y^2), and does not
depend on the frame.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from radet.data.filters import StateFilter
from radet.data.radar_returns import RETURN_COLUMNS, kept_returns, radial_velocity

#: Columns :func:`aggregate_sweeps` can produce (nuScenes), in this order of preference for docs: those of
#: any radar record with a compensated velocity vector.
POINT_COLUMNS: tuple[str, ...] = RETURN_COLUMNS


def sweep_points(
    records: np.ndarray, sensor_to_reference: np.ndarray, time_lag: float
) -> dict[str, np.ndarray]:
    """Columns of one sweep in the reference frame.

    Args:
        records: radar records of one sweep (sensor frame).
        sensor_to_reference: [4, 4] transform sensor -> ego(t_sweep) -> global -> ego(t_ref).
        time_lag: t_ref - t_sweep in seconds (>= 0 for past sweeps).

    Returns:
        float64 columns [N] keyed by :data:`POINT_COLUMNS`: x, y, z (m, reference frame), v_r (m/s,
        compensated radial velocity), rcs (dBsm), dt (s), vx, vy (compensated radial velocity vector
        rotated into the reference frame, m/s), sensor_x, sensor_y, sensor_z (the radar's position at its
        sweep, reference frame, m: the origin of each return's line of sight).
    """
    values = np.stack([records[f] for f in _VALUE_FIELDS], axis=1).astype(np.float64)
    rows = np.broadcast_to(np.asarray(sensor_to_reference, dtype=np.float64)[:3], (len(values), 3, 4))
    return _reference_columns(values, rows, np.full(len(values), float(time_lag)))


def _reference_columns(values: np.ndarray, rows: np.ndarray, lags: np.ndarray) -> dict[str, np.ndarray]:
    """The float64 columns of :data:`POINT_COLUMNS` from record values [N, 6] (:data:`_VALUE_FIELDS`),
    each point's sensor -> reference rows [N, 3, 4] and time lags [N]."""
    position = values[:, 0:3]
    velocity = np.concatenate([values[:, 3:5], np.zeros((len(values), 1))], axis=1)
    moved = np.einsum("nij,nj->ni", rows[:, :, :3], position) + rows[:, :, 3]
    turned = np.einsum("nij,nj->ni", rows[:, :, :3], velocity)
    return {
        "x": moved[:, 0],
        "y": moved[:, 1],
        "z": moved[:, 2],
        "v_r": radial_velocity(values),
        "rcs": values[:, 5],
        "dt": lags,
        "vx": turned[:, 0],
        "vy": turned[:, 1],
        "sensor_x": rows[:, 0, 3],
        "sensor_y": rows[:, 1, 3],
        "sensor_z": rows[:, 2, 3],
    }


#: Record fields the aggregation reads.
_VALUE_FIELDS = ("x", "y", "z", "vx_comp", "vy_comp", "rcs")


def aggregate_sweeps(
    sweeps: Sequence[tuple[np.ndarray, np.ndarray, float]],
    columns: Sequence[str] = ("x", "y", "v_r", "rcs", "dt"),
    point_range: tuple[float, float, float, float] | None = (-60.0, -60.0, 60.0, 60.0),
    state_filter: StateFilter | None = None,
    min_distance: float = 0.0,
) -> np.ndarray:
    """Concatenate sweeps into one float32 point array [N, len(columns)] in the reference frame.

    The same arithmetic as :func:`sweep_points`, done once over the records of all sweeps (each
    point carrying its sweep's transform), so the cost is a few array operations per sample.

    Args:
        sweeps: (records, sensor_to_reference [4, 4] or [3, 4], time_lag s) per sweep.
        columns: names from :data:`POINT_COLUMNS`, in output order.
        point_range: (x_min, y_min, x_max, y_max) in metres; points outside [min, max) are cropped.
        state_filter: the devkit's state filters, applied here (None: keep every record).
        min_distance: drop returns with |x| < d and |y| < d in the sensor frame (the devkit's
            ``remove_close``, default 1 m in ``from_file_multisweep``); 0 keeps all.
    """
    unknown = [c for c in columns if c not in POINT_COLUMNS]
    if unknown or not columns:
        raise KeyError(f"unknown or no point columns {list(columns)}; choose from {list(POINT_COLUMNS)}")
    if not sweeps:
        return np.zeros((0, len(columns)), dtype=np.float32)
    counts = [len(records) for records, _, _ in sweeps]
    layouts = {records.dtype for records, _, _ in sweeps}
    if len(layouts) == 1:  # the usual case: one concatenation, then each field once
        layout = layouts.pop()
        opaque = np.dtype((np.void, layout.itemsize))  # concatenating structured arrays promotes per field
        records = np.concatenate([r.view(opaque) for r, _, _ in sweeps]).view(layout)
        field = records.__getitem__
    else:  # files of different layouts: gather the fields sweep by sweep

        def field(name: str) -> np.ndarray:
            return np.concatenate([r[name] for r, _, _ in sweeps])

    values = np.stack([field(f) for f in _VALUE_FIELDS], axis=1).astype(np.float64)  # [N, 6]
    keep = kept_returns(field, values, state_filter, min_distance)
    rows = np.repeat(np.stack([np.asarray(t, dtype=np.float64)[:3] for _, t, _ in sweeps]), counts, axis=0)[
        keep
    ]
    lags = np.repeat(np.array([lag for _, _, lag in sweeps], dtype=np.float64), counts)[keep]
    merged = _reference_columns(values[keep], rows, lags)
    points = np.stack([merged[c] for c in columns], axis=1).astype(np.float32)
    if point_range is not None:  # on the float32 values, so no returned point lies outside the range
        x, y = merged["x"].astype(np.float32), merged["y"].astype(np.float32)
        x_min, y_min, x_max, y_max = point_range
        points = points[(x >= x_min) & (x < x_max) & (y >= y_min) & (y < y_max)]
    return points
