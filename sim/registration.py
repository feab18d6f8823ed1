"""Depth images re-projected into the colour camera, for sequences whose depth is not
registered to colour (``camera.json``: ``"depth_registered_to_color": false``).

The frame contract wants colour and depth on one pixel grid. Microsoft 7-Scenes ships the
Kinect's raw depth (IR camera) beside its colour images, without a calibration. The
calibration here was estimated on the kitchen sequence ("redkitchen") by fitting the
colour camera (fx = fy, cx, cy) and the cameras' offset along x so that the depth jumps
of 15 frames fall on colour edges (the summed, blurred colour gradient there, Nelder-Mead
from three starts): fx 527.2, cx 322.8, cy 238.1, offset 3.1 cm. That is the Kinect's
known layout (RGB focal length about 525 px, IR 585 px, the cameras about 2.5 cm apart).
On 15 held-out frames the gradient at the depth jumps is 1.44 times that of the raw
images (2.02 vs 1.41; a pure shift of the image, 18 px, gave 1.07)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class DepthToColor:
    """Colour camera intrinsics and the colour camera's position in the depth camera's
    optical frame (metres): p_color = p_depth - offset."""

    fx: float
    fy: float
    cx: float
    cy: float
    offset_m: tuple[float, float, float]


#: Estimated on 7-Scenes redkitchen (see the module docstring).
SEVEN_SCENES_KINECT = DepthToColor(527.2, 527.2, 322.8, 238.1, (0.031, 0.0, 0.0))


def register_depth(
    depth: np.ndarray,
    depth_intrinsics: tuple[float, float, float, float],
    depth_scale: float,
    calibration: DepthToColor,
) -> np.ndarray:
    """``depth`` (H, W) uint16 of the depth camera, seen from the colour camera on the same
    size of grid; the nearest reading wins where several land on one pixel, 0 where none.

    Parameters
    ----------
    depth : (H, W) uint16 depth in sensor units, 0 = no reading
    depth_intrinsics : fx, fy, cx, cy of the depth camera
    depth_scale : sensor units per metre
    calibration : the colour camera (``DepthToColor``)
    """
    if depth.ndim != 2 or depth.dtype != np.uint16:
        raise ValueError("depth must be a (H, W) uint16 array")
    if depth_scale <= 0:
        raise ValueError("depth_scale must be positive")
    fx, fy, cx, cy = depth_intrinsics
    h, w = depth.shape
    v, u = np.nonzero(depth)
    z = depth[v, u].astype(np.float64) / depth_scale
    x = (u - cx) * z / fx - calibration.offset_m[0]
    y = (v - cy) * z / fy - calibration.offset_m[1]
    zc = z - calibration.offset_m[2]
    with np.errstate(divide="ignore", invalid="ignore"):
        uc = np.rint(calibration.cx + calibration.fx * x / zc).astype(np.int64)
        vc = np.rint(calibration.cy + calibration.fy * y / zc).astype(np.int64)
    ok = (zc > 0) & (uc >= 0) & (uc < w) & (vc >= 0) & (vc < h)
    order = np.argsort(-zc[ok], kind="stable")  # far first: nearer readings overwrite
    out = np.zeros_like(depth)
    values = np.clip(np.rint(zc[ok] * depth_scale), 1, 65535).astype(np.uint16)
    out[vc[ok][order], uc[ok][order]] = values[order]
    return out


def color_pose(pose: np.ndarray, calibration: DepthToColor) -> np.ndarray:
    """map <- colour camera, from map <- depth camera."""
    shift = np.eye(4)
    shift[:3, 3] = calibration.offset_m
    return np.asarray(pose, dtype=np.float64) @ shift
