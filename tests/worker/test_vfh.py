"""VFH against hand-computable cases (Rusu et al. 2010, PCL's binning and normalisation)."""

from __future__ import annotations

import numpy as np
import pytest

from models.poses import quaternion_to_matrix
from worker.vfh import BINS_F, SIZE, chi_square, pair_features, vfh


def _plane(n: int = 400, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    pts = np.column_stack([rng.uniform(-0.1, 0.1, n), rng.uniform(-0.1, 0.1, n), np.zeros(n)])
    return pts, np.tile([0.0, 0.0, 1.0], (n, 1))


def test_flat_patch_facing_the_viewpoint():
    """Every normal equals the centroid normal and is orthogonal to the offset: f1 = f2 =
    f3 = 0 (the middle bin, 22, of each 45) and cos = 1 (the last viewpoint bin)."""
    pts, normals = _plane()
    h = vfh(pts, normals, viewpoint=np.array([0.0, 0.0, 2.0]))
    assert h.shape == (SIZE,) == (308,)
    expected = 100.0 * len(pts) / (len(pts) - 1)
    assert h[22] == pytest.approx(expected)
    assert h[BINS_F + 22] == pytest.approx(expected)
    assert h[2 * BINS_F + 22] == pytest.approx(expected)
    assert h[3 * BINS_F : 4 * BINS_F].sum() == 0  # no size component (PCL's default)
    assert h[307] == pytest.approx(100.0)
    assert h.sum() == pytest.approx(3 * expected + 100.0)


def test_viewpoint_component_follows_the_viewing_angle():
    pts, normals = _plane()
    # seen at 60 degrees from the normal: cos = 0.5 -> alpha = 0.75 -> bin 96 of 128
    view = np.array([0.0, np.sin(np.radians(60)), np.cos(np.radians(60))]) * 2.0
    h = vfh(pts, normals, viewpoint=view)
    vp = h[4 * BINS_F :]
    assert int(np.argmax(vp)) in (95, 96)
    assert vp.sum() == pytest.approx(100.0)


def test_rigid_motion_of_cloud_and_viewpoint_leaves_it_unchanged():
    rng = np.random.default_rng(1)
    pts = rng.normal(size=(300, 3)) * 0.05
    normals = pts / np.linalg.norm(pts, axis=1, keepdims=True)  # a noisy sphere
    view = np.array([0.5, 0.2, 1.0])
    q = np.array([0.3, -0.2, 0.5, 0.8])
    r = quaternion_to_matrix(q / np.linalg.norm(q))
    t = np.array([1.0, 2.0, 3.0])
    a = vfh(pts, normals, view)
    b = vfh(pts @ r.T + t, normals @ r.T, view @ r.T + t)
    assert np.allclose(a, b, atol=1e-6)


def test_shapes_differ_more_than_noise():
    pts, normals = _plane(seed=2)
    flat = vfh(pts, normals, np.array([0.0, 0.0, 2.0]))
    rng = np.random.default_rng(3)
    noisy = normals + rng.normal(0, 0.02, normals.shape)
    noisy /= np.linalg.norm(noisy, axis=1, keepdims=True)
    again = vfh(pts, noisy, np.array([0.0, 0.0, 2.0]))
    sphere_pts = rng.normal(size=(400, 3))
    sphere_n = sphere_pts / np.linalg.norm(sphere_pts, axis=1, keepdims=True)
    sphere = vfh(sphere_pts * 0.1, sphere_n, np.array([0.0, 0.0, 2.0]))
    assert chi_square(flat, again) < chi_square(flat, sphere)
    assert chi_square(flat, flat) == 0.0
    assert chi_square(flat, sphere) == pytest.approx(chi_square(sphere, flat))


def test_pair_features_choose_the_source_by_angle():
    """PCL computePairFeatures: swap source and target when the target's normal makes the
    smaller angle with the joining line; phi changes sign accordingly."""
    p1, n1 = np.zeros(3), np.array([0.0, 0.0, 1.0])
    p2 = np.array([[1.0, 0.0, 0.0]])
    n2 = np.array([[1.0, 0.0, 1.0]]) / np.sqrt(2)  # 45 deg to the line, n1 is at 90: swap
    f1, f2, f3, f4, valid = pair_features(p1, n1, p2, n2)
    assert valid[0] and f4[0] == pytest.approx(1.0)
    assert f3[0] == pytest.approx(-1 / np.sqrt(2))  # -angle2 = -(n2 . d)
    # without the swap (n2 perpendicular to the line as well) phi is n1 . d = 0
    _, _, f3b, _, valid_b = pair_features(p1, n1, p2, np.array([[0.0, 1.0, 0.0]]))
    assert valid_b[0] and f3b[0] == pytest.approx(0.0)


def test_input_validation():
    with pytest.raises(ValueError):
        vfh(np.zeros((5, 3)), np.zeros((4, 3)), np.zeros(3))
    assert vfh(np.zeros((1, 3)), np.array([[0, 0, 1.0]]), np.ones(3)).sum() == 0
