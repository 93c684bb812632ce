"""Rigid transforms and quaternions in the nuScenes conventions.

Quaternions are (w, x, y, z), as in the nuScenes tables. A pose (translation t, rotation R)
maps points of its child frame into its parent frame: p_parent = R p_child + t.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np


def yaw_to_quaternion(yaw: float | np.ndarray) -> np.ndarray:
    """Rotation about +z by ``yaw`` (radians) as quaternion(s) (w, x, y, z), shape [..., 4]."""
    half = 0.5 * np.asarray(yaw, dtype=np.float64)
    zeros = np.zeros_like(half)
    return np.stack([np.cos(half), zeros, zeros, np.sin(half)], axis=-1)


def quaternion_to_matrix(q: Sequence[float] | np.ndarray) -> np.ndarray:
    """Rotation matrix [3, 3] of a unit quaternion (w, x, y, z); normalises the input first."""
    w, x, y, z = np.asarray(q, dtype=np.float64) / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def quaternion_yaw(q: Sequence[float] | np.ndarray) -> float:
    """Heading (radians, about +z from +x) of the rotated x axis of quaternion (w, x, y, z)."""
    rotation = quaternion_to_matrix(q)
    return float(np.arctan2(rotation[1, 0], rotation[0, 0]))


def pose_matrix(translation: Sequence[float], rotation: Sequence[float]) -> np.ndarray:
    """Homogeneous 4x4 child->parent transform from a nuScenes translation (metres) and quaternion."""
    matrix = np.eye(4)
    matrix[:3, :3] = quaternion_to_matrix(rotation)
    matrix[:3, 3] = np.asarray(translation, dtype=np.float64)
    return matrix


def invert_pose(matrix: np.ndarray) -> np.ndarray:
    """Inverse of a rigid 4x4 transform (parent->child from child->parent)."""
    inverse = np.eye(4)
    rotation_t = matrix[:3, :3].T
    inverse[:3, :3] = rotation_t
    inverse[:3, 3] = -rotation_t @ matrix[:3, 3]
    return inverse


def transform_points(matrix: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Apply a 4x4 transform to points [N, 3] (metres); returns [N, 3]."""
    return points @ matrix[:3, :3].T + matrix[:3, 3]


def wrap_angle(angle: float | np.ndarray) -> np.ndarray:
    """Wrap radians to [-pi, pi)."""
    return (np.asarray(angle) + np.pi) % (2.0 * np.pi) - np.pi
