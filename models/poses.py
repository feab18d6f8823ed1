"""A frame's pose as a matrix: ROS-order quaternions (x, y, z, w) and map <- camera
transforms, as the frame contract defines them."""

from __future__ import annotations

import numpy as np


def quaternion_to_matrix(q: tuple[float, float, float, float] | np.ndarray) -> np.ndarray:
    """3x3 rotation of a quaternion in ROS order (x, y, z, w); normalised first."""
    x, y, z, w = np.asarray(q, dtype=np.float64)
    norm = np.sqrt(x * x + y * y + z * z + w * w)
    if not np.isfinite(norm) or norm == 0:
        raise ValueError("q must be a finite, non-zero quaternion")
    x, y, z, w = x / norm, y / norm, z / norm, w / norm
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def pose_matrix(
    position: tuple[float, float, float] | np.ndarray,
    orientation: tuple[float, float, float, float] | np.ndarray,
) -> np.ndarray:
    """4x4 homogeneous transform map <- camera from a position and an (x, y, z, w) quaternion."""
    transform = np.eye(4)
    transform[:3, :3] = quaternion_to_matrix(orientation)
    transform[:3, 3] = np.asarray(position, dtype=np.float64)
    return transform
