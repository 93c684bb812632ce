"""BEV geometry of boxes seen from a sensor: corners, the outline facing it, occlusion.

All positions are 2D (metres) in one common frame (global in the generator).
"""

from __future__ import annotations

import numpy as np

from radet.data.geometry import wrap_angle


def box_corners(xy: np.ndarray, yaw: np.ndarray, sizes: np.ndarray) -> np.ndarray:
    """BEV corners [A, 4, 2], counter-clockwise, of boxes with centres [A, 2], yaws [A], (w, l, h) [A, 3]."""
    half_l, half_w = sizes[:, 1] / 2, sizes[:, 0] / 2
    local = np.stack(
        [
            np.stack([half_l, half_w], -1),
            np.stack([-half_l, half_w], -1),
            np.stack([-half_l, -half_w], -1),
            np.stack([half_l, -half_w], -1),
        ],
        axis=1,
    )
    cos, sin = np.cos(yaw)[:, None], np.sin(yaw)[:, None]
    x = local[..., 0] * cos - local[..., 1] * sin
    y = local[..., 0] * sin + local[..., 1] * cos
    return np.stack([x, y], axis=-1) + xy[:, None, :]


def facing_edges(corners: np.ndarray, sensor_xy: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Edges of counter-clockwise boxes and how much of each the sensor sees.

    Returns:
        edges [A, 4, 2] (corner k -> corner k+1), outward unit normals [A, 4, 2], and the
        projected width [A, 4] of each edge as seen from ``sensor_xy`` (0 for edges facing away).
    """
    edges = np.roll(corners, -1, axis=1) - corners
    length = np.linalg.norm(edges, axis=-1)
    normal = np.stack([edges[..., 1], -edges[..., 0]], -1) / np.maximum(length, 1e-9)[..., None]
    direction = sensor_xy - (corners + edges / 2)
    direction /= np.maximum(np.linalg.norm(direction, axis=-1, keepdims=True), 1e-9)
    cos_incidence = np.clip((normal * direction).sum(-1), 0.0, None)
    return edges, normal, length * cos_incidence


def sample_on_outline(
    rng: np.random.Generator, corners: np.ndarray, edges: np.ndarray, projected: np.ndarray, owner: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Points on the visible outline: for each entry of ``owner`` (box index) one point, drawn with
    probability proportional to the projected width of the edges. Returns (points [P, 2], edge index [P])."""
    width = projected.sum(1)
    cumulative = np.cumsum(projected, axis=1) / np.maximum(width, 1e-9)[:, None]
    edge = np.minimum((rng.random(len(owner))[:, None] > cumulative[owner]).sum(1), 3)
    along = rng.random(len(owner))
    return corners[owner, edge] + along[:, None] * edges[owner, edge], edge


def hidden_fraction(
    sensor_xy: np.ndarray, centres: np.ndarray, corners: np.ndarray, opacity: np.ndarray | None = None
) -> np.ndarray:
    """Fraction [A] of each box's angular extent, seen from ``sensor_xy``, covered by nearer boxes.

    Angles are taken relative to each box's centre direction, so boxes across the +-pi cut are
    handled; the sum of overlaps is clipped to 1 (a cheap upper bound of the union). ``opacity``
    [A] in [0, 1] weighs what each box hides (a sensor mounted high sees over low objects).
    """
    offset = centres - sensor_xy
    centre_range = np.hypot(offset[:, 0], offset[:, 1])
    centre_azimuth = np.arctan2(offset[:, 1], offset[:, 0])
    corner_offset = corners - sensor_xy
    corner_azimuth = np.arctan2(corner_offset[..., 1], corner_offset[..., 0])
    relative = wrap_angle(corner_azimuth - centre_azimuth[:, None])
    low, high = relative.min(1), relative.max(1)
    shift = wrap_angle(centre_azimuth[None, :] - centre_azimuth[:, None])  # [a, b]: b's centre seen from a's
    overlap = np.clip(
        np.minimum(high[:, None], shift + high[None]) - np.maximum(low[:, None], shift + low[None]), 0.0, None
    )
    nearer = centre_range[None, :] < centre_range[:, None]
    weight = nearer if opacity is None else nearer * np.asarray(opacity)[None, :]
    covered = (overlap * weight).sum(1)
    return np.clip(covered / np.maximum(high - low, 1e-6), 0.0, 1.0)


def points_in_boxes(points: np.ndarray, xy: np.ndarray, yaw: np.ndarray, sizes: np.ndarray) -> np.ndarray:
    """Boolean [P, A]: BEV point [P, 2] inside box A (centre [A, 2], yaw [A], (w, l, h) [A, 3])."""
    offset = points[:, None, :] - xy[None]
    cos, sin = np.cos(yaw)[None], np.sin(yaw)[None]
    along = offset[..., 0] * cos + offset[..., 1] * sin
    across = -offset[..., 0] * sin + offset[..., 1] * cos
    return (np.abs(along) <= sizes[None, :, 1] / 2) & (np.abs(across) <= sizes[None, :, 0] / 2)
