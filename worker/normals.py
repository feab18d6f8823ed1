"""Surface normals of an organized point cloud (an image of 3-D points), from smoothed
image-space gradients (the "average 3-D gradient" integral-image method of Holzer et al.,
as in PCL's IntegralImageNormalEstimation)."""

from __future__ import annotations

import cv2
import numpy as np

from worker.geometry import finite3


def finite_with_normals(points: np.ndarray, normals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The (N, 3) points and their normals as float64, without the rows where either is
    undefined (NaN); ValueError unless both are (N, 3)."""
    points = np.asarray(points, dtype=np.float64)
    normals = np.asarray(normals, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3 or normals.shape != points.shape:
        raise ValueError("points and normals must both be (N, 3)")
    keep = finite3(points) & finite3(normals)
    return points[keep], normals[keep]


def _box_mean(image: np.ndarray, valid: np.ndarray, size: int) -> np.ndarray:
    """Mean of valid pixels in a size x size window (NaN where no valid pixel)."""
    weight = cv2.boxFilter(valid.astype(np.float32), -1, (size, size), normalize=False)
    out = np.empty_like(image)
    for c in range(image.shape[2]):
        channel = np.where(valid, image[..., c], 0.0).astype(np.float32)
        out[..., c] = cv2.boxFilter(channel, -1, (size, size), normalize=False)
    with np.errstate(invalid="ignore", divide="ignore"):
        out /= weight[..., None]
    out[weight < 1] = np.nan
    return out


def _dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Per-pixel dot product of two (H, W, 3) images."""
    return np.einsum("ijk,ijk->ij", a, b)


def organized_normals(
    points: np.ndarray,
    viewpoint: np.ndarray,
    *,
    smoothing_px: int = 9,
    step_px: int = 4,
    max_depth_change: float = 0.03,
) -> np.ndarray:
    """Unit normals (H, W, 3) oriented towards ``viewpoint``; NaN where undefined.

    Parameters
    ----------
    points : (H, W, 3) points, NaN where there is no reading
    viewpoint : (3,) camera position in the same frame
    smoothing_px : window of the mean filter applied before differencing
    step_px : half-distance of the central differences
    max_depth_change : relative range change (fraction of range) above which a pixel
        straddles a depth discontinuity and gets no normal
    """
    if points.ndim != 3 or points.shape[2] != 3:
        raise ValueError("points must be (H, W, 3)")
    valid = finite3(points)
    smooth = _box_mean(points.astype(np.float32), valid, smoothing_px)
    s = step_px
    dx = np.full_like(smooth, np.nan)
    dy = np.full_like(smooth, np.nan)
    np.subtract(smooth[:, 2 * s :], smooth[:, : -2 * s], out=dx[:, s:-s])
    np.subtract(smooth[2 * s :, :], smooth[: -2 * s, :], out=dy[s:-s, :])
    # dx x dy by components, and norms as square roots of dot products: the same values as
    # np.cross / np.linalg.norm, a third faster (no temporaries of shape (H, W, 3, ...))
    normals = np.empty_like(smooth)
    normals[..., 0] = dx[..., 1] * dy[..., 2] - dx[..., 2] * dy[..., 1]
    normals[..., 1] = dx[..., 2] * dy[..., 0] - dx[..., 0] * dy[..., 2]
    normals[..., 2] = dx[..., 0] * dy[..., 1] - dx[..., 1] * dy[..., 0]
    norm = np.sqrt(_dot(normals, normals))
    with np.errstate(invalid="ignore", divide="ignore"):
        normals /= norm[..., None]
    view = np.asarray(viewpoint).reshape(1, 1, 3)
    to_view = view - points
    flip = _dot(normals, to_view) < 0
    # a product with +-1 per pixel: the same values as ``normals[flip] *= -1``, a third
    # of its time (a boolean index over (H, W) of an (H, W, 3) array is slow)
    normals *= np.where(flip, np.float32(-1), np.float32(1))[..., None]
    # no normal across depth discontinuities (the window mixes two surfaces)
    rng = np.sqrt(_dot(to_view, to_view))
    to_smooth = view - smooth
    rng_s = np.sqrt(_dot(to_smooth, to_smooth))
    with np.errstate(invalid="ignore"):
        broken = np.abs(rng - rng_s) > max_depth_change * rng
    normals[~valid | broken | ~np.isfinite(norm)] = np.nan
    return normals
