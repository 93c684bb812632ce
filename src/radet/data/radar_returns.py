"""Radar returns with an ego-motion compensated velocity vector (nuScenes' ARS 408 clusters and any radar
mapped to that layout): the point columns they give, their radial velocity, the devkit's filters, and the
aggregation of sweeps into one frame.

The ego-motion compensated radial velocity is computed in the sensor frame,
v_r = (x vx_comp + y vy_comp) / sqrt(x^2 + y^2), and does not depend on the frame. Positions go through each
sweep's ``sensor -> reference`` transform, the velocity vectors through its rotation. The batch aggregation
of a dataset sample (:func:`aggregate_sweeps`) and the streaming one (:mod:`radet.data.sweep_buffer`) share
the filters and the radial velocity, so both filter and compensate alike.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from functools import lru_cache

import numpy as np

from radet.data.columns import SENSOR_COLUMNS
from radet.data.filters import StateFilter

#: The point columns of such returns, in this order of preference for docs.
RETURN_COLUMNS: tuple[str, ...] = ("x", "y", "z", "v_r", "rcs", "dt", "vx", "vy", *SENSOR_COLUMNS)


def radial_velocity(values: np.ndarray) -> np.ndarray:
    """The compensated radial velocity v_r [N] (m/s) of record values [N, >=5] (x, y, z, vx_comp, vy_comp in
    the sensor frame): the velocity vector's component along the line of sight in the sensor's xy plane."""
    radius = np.hypot(values[:, 0], values[:, 1])
    return (values[:, 0] * values[:, 3] + values[:, 1] * values[:, 4]) / np.maximum(radius, 1e-6)


@lru_cache(maxsize=64)
def _byte_table(allowed: tuple[int, ...], signed: bool) -> np.ndarray:
    table = np.zeros(256, dtype=bool)
    low, high = (-128, 127) if signed else (0, 255)
    table[[a & 0xFF for a in allowed if low <= a <= high]] = True
    return table


def member(values: np.ndarray, allowed: tuple[int, ...]) -> np.ndarray:
    """``np.isin(values, allowed)`` [N] bool; one table look-up for byte-sized integers (the state fields),
    which a stream of small sweeps calls often enough for ``np.isin``'s set-up to dominate."""
    if values.dtype.kind in "iu" and values.dtype.itemsize == 1:
        return _byte_table(allowed, values.dtype.kind == "i")[values.view(np.uint8)]
    return np.isin(values, allowed, kind="table")


def concatenated_fields(parts: Sequence[np.ndarray]) -> Callable[[str], np.ndarray]:
    """A field of structured arrays ``parts`` concatenated, by name: one concatenation of the raw records
    when they share one layout (the usual case; concatenating structured arrays would promote field by field),
    else field by field. Layouts are compared by identity first: hashing or comparing structured dtypes costs
    more than the rest of a small sweep."""
    layout = parts[0].dtype
    if all(p.dtype is layout or p.dtype == layout for p in parts):
        opaque = np.dtype((np.void, layout.itemsize))
        return np.concatenate([p.view(opaque) for p in parts]).view(layout).__getitem__

    def field(name: str) -> np.ndarray:
        return np.concatenate([p[name] for p in parts])

    return field


def kept_returns(
    field: Callable[[str], np.ndarray],
    values: np.ndarray,
    state_filter: StateFilter | None,
    min_distance: float,
) -> np.ndarray:
    """The returns [N] bool that pass the devkit's state filters and the minimum distance.

    Args:
        field: a record field by name (the state fields are read only with a ``state_filter``).
        values: record values [N, >=2] (x, y first, sensor frame, m).
        state_filter: the devkit's state filters (None: keep every record).
        min_distance: drop returns with |x| < d and |y| < d (the devkit's ``remove_close``); 0 keeps all.
    """
    keep = None
    if state_filter is not None:
        keep = member(field("invalid_state"), state_filter.invalid_states)
        keep &= member(field("dyn_prop"), state_filter.dynprop_states)
        keep &= member(field("ambig_state"), state_filter.ambig_states)
    if min_distance > 0:  # not (|x| < d and |y| < d)
        far = np.maximum(np.abs(values[:, 0]), np.abs(values[:, 1])) >= min_distance
        keep = far if keep is None else keep & far
    return np.ones(len(values), dtype=bool) if keep is None else keep


def sweep_points(
    records: np.ndarray, sensor_to_reference: np.ndarray, time_lag: float
) -> dict[str, np.ndarray]:
    """Columns of one sweep in the reference frame.

    Args:
        records: radar records of one sweep (sensor frame).
        sensor_to_reference: [4, 4] transform sensor -> ego(t_sweep) -> global -> ego(t_ref).
        time_lag: t_ref - t_sweep in seconds (>= 0 for past sweeps).

    Returns:
        float64 columns [N] keyed by :data:`RETURN_COLUMNS`: x, y, z (m, reference frame), v_r (m/s,
        compensated radial velocity), rcs (dBsm), dt (s), vx, vy (compensated radial velocity vector
        rotated into the reference frame, m/s), sensor_x, sensor_y, sensor_z (the radar's position at its
        sweep, reference frame, m: the origin of each return's line of sight).
    """
    values = np.stack([records[f] for f in _VALUE_FIELDS], axis=1).astype(np.float64)
    rows = np.broadcast_to(np.asarray(sensor_to_reference, dtype=np.float64)[:3], (len(values), 3, 4))
    return _reference_columns(values, rows, np.full(len(values), float(time_lag)))


def _reference_columns(values: np.ndarray, rows: np.ndarray, lags: np.ndarray) -> dict[str, np.ndarray]:
    """The float64 columns of :data:`RETURN_COLUMNS` from record values [N, 6] (:data:`_VALUE_FIELDS`),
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
        columns: names from :data:`RETURN_COLUMNS`, in output order.
        point_range: (x_min, y_min, x_max, y_max) in metres; points outside [min, max) are cropped.
        state_filter: the devkit's state filters, applied here (None: keep every record).
        min_distance: drop returns with |x| < d and |y| < d in the sensor frame (the devkit's
            ``remove_close``, default 1 m in ``from_file_multisweep``); 0 keeps all.
    """
    unknown = [c for c in columns if c not in RETURN_COLUMNS]
    if unknown or not columns:
        raise KeyError(f"unknown or no point columns {list(columns)}; choose from {list(RETURN_COLUMNS)}")
    if not sweeps:
        return np.zeros((0, len(columns)), dtype=np.float32)
    counts = [len(records) for records, _, _ in sweeps]
    field = concatenated_fields([records for records, _, _ in sweeps])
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
