"""Camera geometry: rotation matrices as quaternions, depth back-projection, rigid transforms."""

from __future__ import annotations

import numpy as np


def matrix_to_quaternion(rotation: np.ndarray) -> np.ndarray:
    """Quaternion (x, y, z, w) with w >= 0 of a 3x3 rotation matrix (Shepperd's method)."""
    m = np.asarray(rotation, dtype=np.float64)
    if m.shape != (3, 3):
        raise ValueError("rotation must be 3x3")
    trace = np.trace(m)
    if trace > 0:
        s = 2.0 * np.sqrt(trace + 1.0)
        q = [(m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, s / 4]
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = 2.0 * np.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        q = [s / 4, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s, (m[2, 1] - m[1, 2]) / s]
    elif m[1, 1] > m[2, 2]:
        s = 2.0 * np.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        q = [(m[0, 1] + m[1, 0]) / s, s / 4, (m[1, 2] + m[2, 1]) / s, (m[0, 2] - m[2, 0]) / s]
    else:
        s = 2.0 * np.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        q = [(m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, s / 4, (m[1, 0] - m[0, 1]) / s]
    out = np.asarray(q)
    out /= np.linalg.norm(out)
    return -out if out[3] < 0 else out


def transform_points(transform: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Apply a 4x4 rigid transform to (N, 3) points."""
    if transform.shape != (4, 4):
        raise ValueError("transform must be 4x4")
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise ValueError("points must be (N, 3)")
    out = pts @ transform[:3, :3].T
    out += transform[:3, 3]  # in place: one (N, 3) temporary fewer
    return out


# Reductions over a last axis of length 3 are several times slower in numpy than the same
# sums written out over the three components, which give the same values (the same order
# of additions). These are used on whole (H, W, 3) images.
def finite3(a: np.ndarray) -> np.ndarray:
    """Where all three components along the last axis are finite (``isfinite(a).all(-1)``)."""
    return np.isfinite(a[..., 0]) & np.isfinite(a[..., 1]) & np.isfinite(a[..., 2])


def dot3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Dot products along the last axis of length 3 (``np.sum(a * b, axis=-1)``)."""
    out = a[..., 0] * b[..., 0]
    out += a[..., 1] * b[..., 1]
    out += a[..., 2] * b[..., 2]
    return out


def norm3(a: np.ndarray) -> np.ndarray:
    """Lengths along the last axis of length 3 (``np.linalg.norm(a, axis=-1)``)."""
    return np.sqrt(dot3(a, a))


def column_bounds(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(min, max) of each column of an (N, K) array (``a.min(axis=0), a.max(axis=0)``).

    Column by column: numpy reduces a narrow array along axis 0 several times slower than
    each of its columns (0.77 against 0.08 ms for 20,000 x 3; min and max are exact)."""
    cols = range(a.shape[1])
    lo = np.array([a[:, k].min() for k in cols], dtype=a.dtype)
    hi = np.array([a[:, k].max() for k in cols], dtype=a.dtype)
    return lo, hi


def depth_to_metres(depth: np.ndarray, depth_scale: float) -> np.ndarray:
    """Sensor units -> metres (float32); 0 (no reading) stays 0."""
    if depth_scale <= 0:
        raise ValueError("depth_scale must be positive")
    return depth.astype(np.float32) / np.float32(depth_scale)


def backproject(
    depth_m: np.ndarray,
    fx: float,
    fy: float,
    cx: float,
    cy: float,
    *,
    min_depth_m: float = 0.0,
    max_depth_m: float = np.inf,
) -> tuple[np.ndarray, np.ndarray]:
    """Camera-frame points of valid depth pixels (optical frame: x right, y down, z forward).

    Returns
    -------
    points : (N, 3) float64, metres
    index : (N,) int64, flat pixel index ``v * width + u`` of each point
    """
    if depth_m.ndim != 2:
        raise ValueError("depth_m must be (H, W)")
    if fx <= 0 or fy <= 0:
        raise ValueError("fx and fy must be positive")
    height, width = depth_m.shape
    z = depth_m.reshape(-1).astype(np.float64)
    valid = np.isfinite(z) & (z > max(min_depth_m, 0.0)) & (z <= max_depth_m)
    index = np.flatnonzero(valid)
    z = z[index]
    v_int, u_int = np.divmod(index, width)
    u, v = u_int.astype(np.float64), v_int.astype(np.float64)
    points = np.empty((index.size, 3))
    points[:, 0] = (u - cx) * z / fx
    points[:, 1] = (v - cy) * z / fy
    points[:, 2] = z
    return points, index

