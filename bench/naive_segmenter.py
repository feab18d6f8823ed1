"""The naive baseline a user would write instead of deploying objectworld, in plain Open3D:
the dominant plane by RANSAC (1 cm, 3 points, 300 iterations), the points more than 1 cm
above it on the camera's side, DBSCAN (eps 2 cm, 10 points), clusters of at least 200
points. ``objectworld bench segmentation mosd --baseline`` scores it beside the service
on the same scenes with the same scorer."""

from __future__ import annotations

import numpy as np
import open3d as o3d

from service.images import decode_depth


def naive_segments(
    depth_png: bytes,
    intrinsics: dict[str, float],
    depth_scale: float,
    *,
    plane_distance_m: float = 0.01,
    above_m: float = 0.01,
    eps_m: float = 0.02,
    min_cluster_points: int = 10,
    min_points: int = 200,
    seed: int = 0,
) -> list[tuple[int, int, int, int]]:
    """Pixel boxes (u0, v0, u1, v1, exclusive) of the clusters above the dominant plane."""
    depth = decode_depth(depth_png).astype(np.float64) / depth_scale
    v, u = np.nonzero(depth > 0)
    if len(v) < 3:
        return []
    z = depth[v, u]
    fx, fy, cx, cy = (intrinsics[k] for k in ("fx", "fy", "cx", "cy"))
    points = np.column_stack([(u - cx) * z / fx, (v - cy) * z / fy, z])
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
    o3d.utility.random.seed(seed)
    (a, b, c, d), _ = cloud.segment_plane(plane_distance_m, 3, 300)
    distance = points @ np.array([a, b, c]) + d
    above = np.flatnonzero(distance * np.sign(d) > above_m)  # the camera (origin) side
    if not len(above):
        return []
    labels = np.asarray(
        o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points[above])).cluster_dbscan(
            eps_m, min_cluster_points
        )
    )
    boxes = []
    for k in range(int(labels.max()) + 1 if len(labels) else 0):
        members = above[labels == k]
        if len(members) >= min_points:
            boxes.append((int(u[members].min()), int(v[members].min()),
                          int(u[members].max()) + 1, int(v[members].max()) + 1))  # fmt: skip
    return boxes
