"""Sensor models: Kinect-like depth noise and a robot's localization error."""

from __future__ import annotations

import numpy as np

MIN_RANGE_M = 0.45
DROPOUT_START_M = 4.0
MAX_RANGE_M = 5.0
GRAZING_START_DEG = 75.0
GRAZING_END_DEG = 88.0
RANDOM_DROPOUT = 0.002


def kinect_sigma_m(z: np.ndarray | float) -> np.ndarray | float:
    """Axial noise of a Kinect at depth z (m): 0.0012 + 0.0019 (z - 0.4)^2 (Nguyen et al. 2012)."""
    return 0.0012 + 0.0019 * (np.asarray(z) - 0.4) ** 2


def noisy_depth_mm(
    depth_m: np.ndarray, cos_incidence: np.ndarray, rng: np.random.Generator
) -> np.ndarray:
    """Noisy 16-bit depth in mm: Gaussian axial noise, 1 mm quantisation, no reading closer
    than 0.45 m, dropouts rising from 75 deg incidence and from 4 m to 5 m, rare random ones.

    ``depth_m`` holds the true z depth (inf where the ray hit nothing)."""
    z = np.where(np.isfinite(depth_m), depth_m, 0.0)
    noisy = z + rng.normal(0.0, 1.0, z.shape) * kinect_sigma_m(z)
    angle = np.degrees(np.arccos(np.clip(np.abs(cos_incidence), 0.0, 1.0)))
    p_grazing = np.clip((angle - GRAZING_START_DEG) / (GRAZING_END_DEG - GRAZING_START_DEG), 0, 1)
    p_range = np.clip((z - DROPOUT_START_M) / (MAX_RANGE_M - DROPOUT_START_M), 0, 1)
    p_drop = 1 - (1 - p_grazing) * (1 - p_range) * (1 - RANDOM_DROPOUT)
    keep = (z >= MIN_RANGE_M) & (rng.random(z.shape) >= p_drop)
    mm = np.where(keep, np.rint(noisy * 1000.0), 0)
    return np.clip(mm, 0, 65535).astype(np.uint16)


def localization_error(
    camera_to_map: np.ndarray,
    rng: np.random.Generator,
    *,
    position_sigma_m: float,
    yaw_sigma_deg: float,
) -> np.ndarray:
    """The pose a localized mobile base would report: x/y error and a yaw error about the
    map z axis through the camera (what a 2-D localizer gets wrong)."""
    yaw = np.radians(rng.normal(0.0, yaw_sigma_deg))
    c, s = np.cos(yaw), np.sin(yaw)
    rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    noisy = camera_to_map.copy()
    noisy[:3, :3] = rz @ camera_to_map[:3, :3]
    noisy[:2, 3] += rng.normal(0.0, position_sigma_m, 2)
    return noisy
