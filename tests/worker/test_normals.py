"""Organized (image) normals on constructed point images."""

from __future__ import annotations

import numpy as np

from worker.normals import organized_normals


def _plane_image(normal: np.ndarray, h: int = 40, w: int = 50) -> np.ndarray:
    """An (h, w, 3) image of points on the plane through the origin with this normal."""
    normal = normal / np.linalg.norm(normal)
    u = np.cross(normal, [0.0, 0.0, 1.0] if abs(normal[2]) < 0.9 else [1.0, 0.0, 0.0])
    u /= np.linalg.norm(u)
    v = np.cross(normal, u)
    a, b = np.meshgrid(np.linspace(-0.5, 0.5, w), np.linspace(-0.4, 0.4, h))
    return a[..., None] * u + b[..., None] * v


def test_normals_of_a_plane_point_towards_the_viewpoint_from_either_side():
    normal = np.array([0.2, -0.3, 1.0])
    normal /= np.linalg.norm(normal)
    points = _plane_image(normal)
    for side in (1.0, -1.0):  # the camera above the plane, then below it
        got = organized_normals(points, side * 2.0 * normal)
        inner = got[8:-8, 8:-8].reshape(-1, 3)
        assert np.isfinite(inner).all()
        assert np.allclose(inner, side * normal, atol=1e-5)
        # each pixel's normal agrees with the direction to the camera
        to_view = side * 2.0 * normal - points[8:-8, 8:-8].reshape(-1, 3)
        assert ((inner * to_view).sum(axis=1) > 0).all()


def test_no_normal_where_there_is_no_point_or_across_a_depth_jump():
    points = _plane_image(np.array([0.0, 0.0, 1.0]))
    points[20, 25] = np.nan
    points[:, 40:, 2] += 0.5  # a step the smoothing window would straddle
    got = organized_normals(points, np.array([0.0, 0.0, 3.0]))
    assert np.isnan(got[20, 25]).all()
    assert np.isnan(got[20, 38:42]).all()
    assert np.allclose(got[20, 8:20], [0.0, 0.0, 1.0], atol=1e-5)
    assert np.allclose(got[10, 8:28], [0.0, 0.0, 1.0], atol=1e-5)
