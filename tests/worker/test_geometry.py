"""Poses, quaternions and back-projection against hand-computed values."""

from __future__ import annotations

import numpy as np
import pytest

from models.depth_grid import DEPTH_GRID_SHAPE, depth_grid
from models.poses import pose_matrix, quaternion_to_matrix
from worker.cloud import bounding_box, frame_cloud
from worker.geometry import (
    backproject,
    column_bounds,
    dot3,
    finite3,
    matrix_to_quaternion,
    norm3,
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


def test_depth_grid_is_the_median_reading_of_each_cell():
    depth = np.full((480, 640), 2.0, np.float32)
    depth[:, 320:] = 1.234
    depth[0:16, 0:16] = 0.0  # cell (0, 0): no reading
    depth[16:32, 0:8] = np.nan  # cell (1, 0): half unread, the rest 2.0
    depth[32:36, 0:16] = 3.0  # cell (2, 0): a quarter of its readings far
    depth[48:64, 0:10] = 0.0  # cell (3, 0): under half read
    grid = depth_grid(depth)
    assert grid.shape == DEPTH_GRID_SHAPE and grid.dtype == np.uint16
    assert grid[0, 0] == 0
    assert grid[1, 0] == 2000
    assert grid[2, 0] == 2000
    assert grid[3, 0] == 0
    assert (grid[5, :20] == 2000).all() and (grid[5, 20:] == 1234).all()
    assert (depth_grid(np.ones((20, 30), np.float32)) == 0).all()  # too small to say


def test_three_component_reductions_equal_numpys_exactly():
    rng = np.random.default_rng(5)
    a = rng.normal(size=(40, 30, 3))
    b = rng.normal(size=(40, 30, 3))
    a[3, 4, 1] = np.nan
    a[7, 2, 2] = np.inf
    assert np.array_equal(finite3(a), np.isfinite(a).all(axis=2))
    assert finite3(a).sum() == 40 * 30 - 2
    assert np.array_equal(dot3(a, b), np.sum(a * b, axis=2), equal_nan=True)
    assert np.array_equal(norm3(a), np.linalg.norm(a, axis=2), equal_nan=True)
    assert norm3(np.array([[3.0, 4.0, 12.0]]))[0] == 13.0


def test_column_bounds_equal_numpys_reductions_along_the_first_axis():
    rng = np.random.default_rng(6)
    for a in (
        rng.normal(size=(500, 3)).astype(np.float32),
        rng.normal(size=(40, 3))[:, :2],  # a strided view
        rng.integers(-50, 50, size=(300, 3)),
        np.array([[2.0, -1.0]]),
    ):
        lo, hi = column_bounds(a)
        assert lo.dtype == a.dtype and hi.dtype == a.dtype
        assert np.array_equal(lo, a.min(axis=0)) and np.array_equal(hi, a.max(axis=0))
    assert [v.tolist() for v in column_bounds(np.array([[1, 5], [3, -2]]))] == [[1, -2], [3, 5]]
