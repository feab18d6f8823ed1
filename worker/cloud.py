"""Step 1 of Mason 2014 Sec. IV: a localized RGB-D frame as a map-frame point cloud."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from worker.geometry import backproject, column_bounds, depth_to_metres, transform_points


@dataclass(frozen=True)
class FrameCloud:
    """Map-frame points of one frame with the pixel each came from."""

    points: np.ndarray  # (N, 3) map frame, metres
    index: np.ndarray  # (N,) flat pixel index v * width + u
    camera_points: np.ndarray  # (N, 3) camera optical frame
    width: int
    height: int

    @property
    def size(self) -> int:
        return int(self.points.shape[0])


def frame_cloud(
    depth: np.ndarray,
    depth_scale: float,
    intrinsics: tuple[float, float, float, float],
    camera_to_map: np.ndarray,
    *,
    min_depth_m: float = 0.2,
    max_depth_m: float = 10.0,
) -> FrameCloud:
    """Back-project a 16-bit depth image with (fx, fy, cx, cy) and move it to the map frame.

    Depths outside [min_depth_m, max_depth_m] are dropped (no Kinect reading is valid there).
    """
    if depth.ndim != 2:
        raise ValueError("depth must be (H, W)")
    fx, fy, cx, cy = intrinsics
    depth_m = depth_to_metres(depth, depth_scale)
    cam, index = backproject(
        depth_m, fx, fy, cx, cy, min_depth_m=min_depth_m, max_depth_m=max_depth_m
    )
    return FrameCloud(
        points=transform_points(camera_to_map, cam),
        index=index,
        camera_points=cam,
        width=depth.shape[1],
        height=depth.shape[0],
    )


def bounding_box(points: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """Axis-aligned (min, max) of (N, 3) points, None when there are none."""
    if points.shape[0] == 0:
        return None
    return column_bounds(np.asarray(points))
