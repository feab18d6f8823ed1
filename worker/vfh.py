"""Viewpoint Feature Histogram (Rusu, Bradski, Thibaux, Hsu, IROS 2010), 308 bins, in numpy.

Layout and normalisation follow the PCL implementation Mason 2014 used (Sec. VI-B):
bins 0-44 f1 (angle theta, [-pi, pi]), 45-89 f2 (alpha, [-1, 1]), 90-134 f3 (phi, [-1, 1]),
135-179 f4 (distance; zero unless ``size_component``, PCL's default), 180-307 the viewpoint
component (cosine between each normal and the direction to the viewpoint). Each component
sums to 100 (``100 / N`` per point), so chi-square distances are on the paper's scale (F=121).
"""

from __future__ import annotations

import numpy as np

from worker.normals import finite_with_normals

BINS_F = 45
BINS_VP = 128
SIZE = 3 * BINS_F + BINS_F + BINS_VP  # 308


def pair_features(
    p1: np.ndarray, n1: np.ndarray, p2: np.ndarray, n2: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Darboux-frame features between one source (p1, n1) and many targets (p2, n2).

    Rusu 2010 Sec. III (PCL ``computePairFeatures``): the source is whichever of the pair
    makes the smaller angle with the line joining them. Returns (f1 theta, f2 alpha, f3 phi,
    f4 distance, valid)."""
    d = p2 - p1
    f4 = np.linalg.norm(d, axis=1)
    valid = f4 > 0
    safe = np.where(valid, f4, 1.0)
    du = d / safe[:, None]
    n1b = np.broadcast_to(n1, p2.shape)
    angle1 = du @ n1
    angle2 = np.sum(n2 * du, axis=1)
    swap = np.arccos(np.clip(np.abs(angle1), 0, 1)) > np.arccos(np.clip(np.abs(angle2), 0, 1))
    src = np.where(swap[:, None], n2, n1b)
    dst = np.where(swap[:, None], n1b, n2)
    dd = np.where(swap[:, None], -d, d)
    f3 = np.where(swap, -angle2, angle1)
    v = np.cross(dd, src)
    v_norm = np.linalg.norm(v, axis=1)
    valid &= v_norm > 0
    v = v / np.where(v_norm > 0, v_norm, 1.0)[:, None]
    w = np.cross(src, v)
    f2 = np.sum(v * dst, axis=1)
    f1 = np.arctan2(np.sum(w * dst, axis=1), np.sum(src * dst, axis=1))
    return f1, f2, f3, f4, valid


def _bin(values: np.ndarray, lo: float, hi: float, bins: int) -> np.ndarray:
    index = np.floor(bins * (values - lo) / (hi - lo)).astype(np.int64)
    return np.clip(index, 0, bins - 1)


def vfh(
    points: np.ndarray,
    normals: np.ndarray,
    viewpoint: np.ndarray,
    *,
    size_component: bool = False,
) -> np.ndarray:
    """The 308-bin VFH of a cluster with unit normals, seen from ``viewpoint``."""
    points, normals = finite_with_normals(points, normals)
    out = np.zeros(SIZE)
    if len(points) < 2:
        return out
    centroid = points.mean(axis=0)
    n_c = normals.mean(axis=0)  # PCL: the mean of the normals, not re-normalised
    f1, f2, f3, f4, valid = pair_features(centroid, n_c, points, normals)
    incr = 100.0 / max(len(points) - 1, 1)
    for offset, values, lo, hi in (
        (0, f1, -np.pi, np.pi),
        (BINS_F, f2, -1.0, 1.0),
        (2 * BINS_F, f3, -1.0, 1.0),
    ):
        np.add.at(out, offset + _bin(values[valid], lo, hi, BINS_F), incr)
    if size_component:
        max_d = float(f4[valid].max()) if valid.any() else 1.0
        np.add.at(out, 3 * BINS_F + _bin(f4[valid] / max_d, 0.0, 1.0, BINS_F), incr)
    to_view = viewpoint - centroid
    to_view = to_view / np.linalg.norm(to_view)
    alpha = (normals @ to_view + 1.0) * 0.5
    np.add.at(out, 4 * BINS_F + _bin(alpha, 0.0, 1.0, BINS_VP), 100.0 / len(points))
    return out


def chi_square(a: np.ndarray, b: np.ndarray) -> float:
    """Chi-square distance sum (a - b)^2 / (a + b) over bins where a + b > 0 (as in FLANN)."""
    s = a + b
    nz = s > 0
    return float(np.sum((a[nz] - b[nz]) ** 2 / s[nz]))
