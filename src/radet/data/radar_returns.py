"""Radar returns with an ego-motion compensated velocity vector (nuScenes' ARS 408 clusters and any radar
mapped to that layout): the point columns they give, their radial velocity and the devkit's filters.

Shared by the batch aggregation of a dataset sample (:func:`radet.data.nuscenes.radar.aggregate_sweeps`)
and the streaming one (:mod:`radet.data.sweep_buffer`), so both filter and compensate alike.
"""

from __future__ import annotations

from collections.abc import Callable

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
    keep = np.ones(len(values), dtype=bool)
    if state_filter is not None:
        keep &= np.isin(field("invalid_state"), state_filter.invalid_states, kind="table")
        keep &= np.isin(field("dyn_prop"), state_filter.dynprop_states, kind="table")
        keep &= np.isin(field("ambig_state"), state_filter.ambig_states, kind="table")
    if min_distance > 0:
        keep &= ~((np.abs(values[:, 0]) < min_distance) & (np.abs(values[:, 1]) < min_distance))
    return keep
