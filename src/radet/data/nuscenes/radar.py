"""Radar files -> points in the reference frame: nuScenes' use of the generic aggregation.

The reference frame of a sample is the ego frame at the timestamp of its LIDAR_TOP keyframe
(x forward, y left, z up, metres). For every sweep s of every radar the index holds the
4x4 transform ``sensor -> ego(t_s) -> global -> ego(t_ref)``; positions go through all of it and
the velocity vectors (vx_comp, vy_comp) through its rotation (the devkit's
``from_file_multisweep`` transforms positions only): :func:`radet.data.radar_returns.aggregate_sweeps`,
which a streaming detector shares (:mod:`radet.data.sweep_buffer`).
"""

from __future__ import annotations

from radet.data.radar_returns import RETURN_COLUMNS, aggregate_sweeps, sweep_points

__all__ = ["POINT_COLUMNS", "aggregate_sweeps", "sweep_points"]

#: Columns :func:`aggregate_sweeps` can produce for a nuScenes sample, in this order of preference for docs.
POINT_COLUMNS: tuple[str, ...] = RETURN_COLUMNS
