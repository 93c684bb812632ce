"""The transform tree against closed forms: a yaw rate between two stamps, chains of static and dynamic
edges, and the lookups tf2 refuses (no such frame, no transform at that time)."""

from __future__ import annotations

import numpy as np
import pytest

from radet.data.geometry import invert_pose, pose_matrix, yaw_to_quaternion
from radet.data.ros.tf import TransformError, TransformTree


def _tree() -> TransformTree:
    tree = TransformTree()
    tree.add_static("base_link", "radar_mount", (3.4, 0.0, 0.5), tuple(yaw_to_quaternion(0.2)))
    tree.add_static("radar_mount", "radar_front", (0.1, 0.0, 0.0), tuple(yaw_to_quaternion(-0.05)))
    # the ego at 1 s and 2 s: 10 m/s along +x while turning from 0.1 to 0.5 rad
    tree.add_dynamic("odom", "base_link", 1_000_000_000, (100.0, 20.0, 0.0), tuple(yaw_to_quaternion(0.1)))
    tree.add_dynamic("odom", "base_link", 2_000_000_000, (110.0, 20.0, 0.0), tuple(yaw_to_quaternion(0.5)))
    return tree


def test_lookups_interpolate_between_stamps_and_chain_edges() -> None:
    tree = _tree()
    at_stamp = tree.lookup("odom", "base_link", 1_000_000_000)
    np.testing.assert_array_equal(at_stamp, pose_matrix((100.0, 20.0, 0.0), yaw_to_quaternion(0.1)))
    quarter = tree.lookup("odom", "base_link", 1_250_000_000)
    np.testing.assert_allclose(quarter[:3, 3], [102.5, 20.0, 0.0], atol=1e-12)
    assert np.arctan2(quarter[1, 0], quarter[0, 0]) == pytest.approx(0.2, abs=1e-12)  # slerp: yaw linear
    extrinsics = tree.lookup("base_link", "radar_front", 1_500_000_000)
    expected = pose_matrix((3.4, 0.0, 0.5), yaw_to_quaternion(0.2)) @ pose_matrix(
        (0.1, 0.0, 0.0), yaw_to_quaternion(-0.05)
    )
    np.testing.assert_allclose(extrinsics, expected, atol=1e-12)
    # the other way round, and across the tree: odom <- base_link <- mount <- radar
    np.testing.assert_allclose(tree.lookup("radar_front", "base_link", 0), invert_pose(expected), atol=1e-12)
    through = tree.lookup("odom", "radar_front", 1_000_000_000)
    np.testing.assert_allclose(through, at_stamp @ expected, atol=1e-12)


def test_lookups_tf2_refuses_are_one_line_errors() -> None:
    tree = _tree()
    with pytest.raises(
        TransformError, match=r"no transform odom -> base_link at 2\.500000 s.*1\.000000 \.\. 2"
    ):
        tree.lookup("odom", "base_link", 2_500_000_000)
    with pytest.raises(TransformError, match="no transform reaches frame 'radar_rear'"):
        tree.lookup("base_link", "radar_rear", 1_000_000_000)
    tree.add_static("map_origin", "gnss", (0, 0, 0), (1, 0, 0, 0))
    with pytest.raises(TransformError, match="not connected"):
        tree.lookup("gnss", "radar_front", 1_000_000_000)
    with pytest.raises(TransformError, match="goes backwards"):
        tree.add_dynamic("odom", "base_link", 1_500_000_000, (0, 0, 0), (1, 0, 0, 0))
    with pytest.raises(TransformError, match="two parents"):
        tree.add_static("odom", "radar_mount", (0, 0, 0), (1, 0, 0, 0))
