"""Poses, quaternions and back-projection against hand-computed values."""

from __future__ import annotations

import numpy as np
import pytest

from worker.cloud import bounding_box, frame_cloud
from worker.geometry import (
    backproject,
    matrix_to_quaternion,
    pose_matrix,
    quaternion_to_matrix,
    transform_points,
)


def test_quaternion_known_rotations():
    assert np.allclose(quaternion_to_matrix((0, 0, 0, 1)), np.eye(3))
    s = np.sqrt(0.5)
    rz90 = quaternion_to_matrix((0, 0, s, s))
    assert np.allclose(rz90 @ [1, 0, 0], [0, 1, 0])
    optical = quaternion_to_matrix((-0.5, 0.5, -0.5, 0.5))
    assert np.allclose(optical, [[0, 0, 1], [-1, 0, 0], [0, -1, 0]])


def test_matrix_quaternion_round_trip():
    rng = np.random.default_rng(0)
    for _ in range(50):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        q = q if q[3] >= 0 else -q
        assert np.allclose(matrix_to_quaternion(quaternion_to_matrix(q)), q, atol=1e-9)


def test_backproject_pixel_rays():
    depth = np.zeros((4, 6), np.float32)
    depth[1, 2] = 2.0
    depth[3, 5] = 1.0
    points, index = backproject(depth, 10.0, 20.0, 2.0, 1.0)
    assert index.tolist() == [1 * 6 + 2, 3 * 6 + 5]
    assert np.allclose(points, [[0.0, 0.0, 2.0], [0.3, 0.1, 1.0]])


def test_frame_cloud_moves_points_to_map():
    depth = np.full((2, 2), 1000, np.uint16)
    pose = pose_matrix((1.0, 2.0, 3.0), (-0.5, 0.5, -0.5, 0.5))
    cloud = frame_cloud(depth, 1000.0, (1.0, 1.0, 0.5, 0.5), pose)
    assert cloud.size == 4
    lo, hi = bounding_box(cloud.points)
    assert np.allclose(lo, [2.0, 1.5, 2.5]) and np.allclose(hi, [2.0, 2.5, 3.5])
    assert bounding_box(np.zeros((0, 3))) is None


def test_input_validation():
    with pytest.raises(ValueError, match="fx"):
        backproject(np.ones((2, 2)), -1.0, 1.0, 0, 0)
    with pytest.raises(ValueError, match="quaternion"):
        quaternion_to_matrix((0, 0, 0, 0))
    with pytest.raises(ValueError, match="points"):
        transform_points(np.eye(4), np.ones((3, 2)))
