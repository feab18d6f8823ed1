"""The backtracking segmenter of Mason, Marthi & Parr 2012 (Sec. VI): in an earlier frame
that saw the features which have now gone, mask the planes (RANSAC) and the depth edges,
and flood-fill from the features' pixels; a region that holds at least three of them and is
no larger than 0.7 m on any side is the object that went away. Where the frame was
segmented (Mason 2014 Sec. IV), its segment holding three of them comes first
(``backtrack_segments``). Pure: arrays in, arrays out."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from worker.feature_map import project
from worker.geometry import backproject
from worker.planes import depth_sigma_m
from worker.segmentation import depth_edges


@dataclass(frozen=True)
class BacktrackSegment:
    pixels: np.ndarray  # flat pixel indices (v * width + u), sorted
    cluster_ids: np.ndarray  # the disappeared clusters whose pixels seeded it
    extent_m: tuple[float, float, float]  # map-frame bounding box sides
    centroid: tuple[float, float, float]  # map frame


_NEIGHBOURHOOD = ((0, 0), (-1, 0), (1, 0), (0, -1), (0, 1), (-1, -1), (1, 1), (-1, 1), (1, -1))


def fit_planes(
    points: np.ndarray,
    *,
    rng: np.random.Generator | int | None = None,
    distance_m: float = 0.01,
    min_share: float = 0.05,
    max_planes: int = 6,
    iterations: int = 300,
    sample: int = 4000,
) -> list[tuple[np.ndarray, float]]:
    """Planes (unit normal n, offset o with n.x + o = 0) found one after another by RANSAC
    (Sec. VI uses PCL's), each holding at least ``min_share`` of the points; the inliers of
    each are taken out before the next search. Scored on a random subsample for speed."""
    rng = np.random.default_rng(rng)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError("points must be (N, 3)")
    left = points if len(points) <= sample else points[rng.choice(len(points), sample, False)]
    need = max(int(min_share * len(left)), 3)
    planes: list[tuple[np.ndarray, float]] = []
    while len(planes) < max_planes and len(left) >= need:
        tri = left[rng.integers(0, len(left), size=(iterations, 3))]
        normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        norm = np.linalg.norm(normals, axis=1)
        ok = norm > 1e-9
        if not ok.any():
            break
        normals = normals[ok] / norm[ok, None]
        offsets = -np.einsum("ij,ij->i", normals, tri[ok, 0])
        counts = (np.abs(left @ normals.T + offsets) < distance_m).sum(axis=0)
        best = int(np.argmax(counts))
        if counts[best] < need:
            break
        inliers = np.abs(left @ normals[best] + offsets[best]) < distance_m
        # least-squares refit on the inliers
        centre = left[inliers].mean(axis=0)
        normal = np.linalg.svd(left[inliers] - centre, full_matrices=False)[2][2]
        planes.append((normal, float(-normal @ centre)))
        left = left[np.abs(left @ normal - normal @ centre) >= distance_m]
    return planes


@dataclass(frozen=True)
class FrameRegions:
    """The part of Sec. VI that depends on the frame alone, whatever the seeds: its depth and
    the labels of the connected regions left when its planes and depth edges are masked.
    A frame is looked back at by one backtracking after another, so a worker keeps these."""

    depth_m: np.ndarray  # (H, W) metres, 0: no reading
    labels: np.ndarray  # (H * W,) int32; 0: masked (a plane, a depth edge, no depth)
    count: int  # labels are 1 .. count - 1

    @property
    def nbytes(self) -> int:
        return int(self.depth_m.nbytes + self.labels.nbytes)


def frame_regions(
    depth_m: np.ndarray,
    intrinsics: tuple[float, float, float, float],
    *,
    rng: np.random.Generator | int | None = None,
    plane_distance_m: float = 0.01,
    support_pixels: np.ndarray | None = None,
) -> FrameRegions:
    """Mask the frame's planes and depth edges and label what is left (4-connected).
    Plane pixels are those within ``plane_distance_m`` (plus the noise at their depth) of a
    RANSAC plane, and ``support_pixels`` (flat indices): the supporting surfaces the
    pipeline found in the frame. Depth edges are those of
    ``worker.segmentation.depth_edges``.

    Deviation from Sec. VI: its RANSAC planes are the dominant ones (each at least 5% of
    the frame); a shelf board or a small table top in a frame that also sees a wall and a
    floor holds less, so the objects on it stayed joined to the furniture in one region
    over 0.7 m, and were dropped. The supporting planes of Mason 2014 Sec. IV (horizontal,
    found per frame by ``worker.planes.detect_horizontal_planes``) are masked as well."""
    if depth_m.ndim != 2:
        raise ValueError("depth_m must be (H, W)")
    h, w = depth_m.shape
    fx, fy, cx, cy = intrinsics
    cam, index = backproject(depth_m, fx, fy, cx, cy, min_depth_m=0.1)
    if len(cam) == 0:
        return FrameRegions(depth_m, np.zeros(h * w, np.int32), 1)
    # planes in the camera frame (the mask is all that is needed of them)
    mask = np.ones(h * w, bool)  # True: not to be filled
    free = np.ones(len(cam), bool)
    tol = plane_distance_m + 3.0 * depth_sigma_m(cam[:, 2])  # once: most of a plane's cost
    for normal, offset in fit_planes(cam, rng=rng, distance_m=plane_distance_m):
        free &= np.abs(cam @ normal + offset) >= tol
    mask[index[free]] = False
    if support_pixels is not None:
        mask[support_pixels] = True
    mask |= depth_edges(depth_m).reshape(-1)
    count, labels = cv2.connectedComponents(
        (~mask).reshape(h, w).astype(np.uint8), connectivity=4, ltype=cv2.CV_32S
    )
    return FrameRegions(depth_m, labels.reshape(-1), int(count))


def backtrack_segments(
    depth_m: np.ndarray | FrameRegions,
    intrinsics: tuple[float, float, float, float],
    pose: np.ndarray,
    cluster_points: np.ndarray,
    cluster_ids: np.ndarray,
    *,
    rng: np.random.Generator | int | None = None,
    min_clusters: int = 3,
    max_extent_m: float = 0.7,
    plane_distance_m: float = 0.01,
    seed_slack_m: float = 0.03,
    pipeline_segments: list[np.ndarray] | None = None,
    flood_fill: bool = True,
) -> list[BacktrackSegment]:
    """Sec. VI on one earlier frame (its depth, or its ``frame_regions`` made already): the
    regions of the planes-and-edges mask's complement that the disappeared clusters (map
    points ``cluster_points``) fall in.

    A cluster seeds only where this frame saw it: its projection lies in the image and the
    depth there agrees with it (within ``seed_slack_m`` plus the noise); a cluster hidden in
    this frame says nothing about the region in front of it.

    ``pipeline_segments``: the frame's own segments (flat pixel indices), the pipeline's
    (Mason 2014 Sec. IV: cut at depth edges, concavities and colour). Where given, a
    segment holding ``min_clusters`` of the seeds (no larger than ``max_extent_m``) is
    the object, and the flood fill takes the seeds left. Deviation from Sec. VI, whose
    system had no segmentation of its own: its regions are parted only by planes and
    depth edges, so an object touching its furniture or its neighbour was one region over
    0.7 m (dropped), and an object parted by its own depth edges (a bowl's rim over its
    inside) was pieces holding too few seeds each (dropped, or cut short). Without
    ``flood_fill`` only the pipeline's segments are taken.
    """
    if cluster_points.shape != (len(cluster_ids), 3):
        raise ValueError("cluster_points must be (len(cluster_ids), 3)")
    if len(cluster_ids) == 0:
        if not isinstance(depth_m, FrameRegions) and depth_m.ndim != 2:
            raise ValueError("depth_m must be (H, W)")
        return []
    regions = (
        depth_m
        if isinstance(depth_m, FrameRegions)
        else frame_regions(depth_m, intrinsics, rng=rng, plane_distance_m=plane_distance_m)
    )
    depth, labels = regions.depth_m, regions.labels
    h, w = depth.shape
    z, uv = project(cluster_points, pose, intrinsics)
    with np.errstate(invalid="ignore"):
        inside = (z > 0.1) & (uv[:, 0] >= 0) & (uv[:, 0] < w - 0.5) & (uv[:, 1] >= 0) & (
            uv[:, 1] < h - 0.5
        )
    # region (0: masked): (cluster row, seed pixel)
    seeds: dict[int, list[tuple[int, int]]] = {}
    slacks = seed_slack_m + 3.0 * depth_sigma_m(z)
    for k in np.flatnonzero(inside):
        u, v = int(round(uv[k, 0])), int(round(uv[k, 1]))
        # a corner keypoint sits on a silhouette: look for the region in a 3x3 neighbourhood
        masked = None  # the first pixel there that agrees but is masked
        for dv, du in _NEIGHBOURHOOD:
            uu, vv = min(max(u + du, 0), w - 1), min(max(v + dv, 0), h - 1)
            reading = float(depth[vv, uu])
            if reading <= 0 or abs(reading - z[k]) > slacks[k]:
                continue
            lab = int(labels[vv * w + uu])
            if lab > 0:
                seeds.setdefault(lab, []).append((int(k), vv * w + uu))
                break
            masked = vv * w + uu if masked is None else masked
        else:
            if masked is not None:
                seeds.setdefault(0, []).append((int(k), masked))
    out: list[BacktrackSegment] = []
    if pipeline_segments:  # the frame's own segments first
        # a seed on a masked pixel counts here: the mask bounds the flood fill, and a
        # segment has its own bounds (a book lying flat: its top is a supporting plane)
        held = [(k, p, lab) for lab, members in seeds.items() for k, p in members]
        at = np.array([p for _, p, _ in held])
        used = np.zeros(len(held), bool)
        for part in pipeline_segments:
            hits = np.flatnonzero(np.isin(at, part) & ~used)
            rows = [held[i][0] for i in hits]
            if len(set(rows)) < min_clusters:
                continue
            seg = _segment(depth, part, rows, cluster_ids, intrinsics, pose)
            if seg is not None and max(seg.extent_m) <= max_extent_m:
                out.append(seg)
                used[hits] = True
        seeds = {}
        for (row, p, region), taken in zip(held, used.tolist(), strict=True):
            if not taken:
                seeds.setdefault(region, []).append((row, p))
    for lab, members in sorted(seeds.items() if flood_fill else []):
        if lab == 0 or len({k for k, _ in members}) < min_clusters or lab >= regions.count:
            continue
        rows = [k for k, _ in members]
        seg = _segment(depth, np.flatnonzero(labels == lab), rows, cluster_ids, intrinsics, pose)
        if seg is not None and max(seg.extent_m) <= max_extent_m:
            out.append(seg)
    return out


def _segment(
    depth: np.ndarray, pixels: np.ndarray, rows: list[int], cluster_ids: np.ndarray,
    intrinsics: tuple[float, float, float, float], pose: np.ndarray,
) -> BacktrackSegment | None:  # fmt: skip
    """The segment of ``pixels`` seeded by the clusters at ``rows``: its map-frame box sides
    and centroid; None when no pixel has a depth reading."""
    pts = _map_points(depth, pixels, intrinsics, pose)
    if len(pts) == 0:
        return None
    extent = pts.max(axis=0) - pts.min(axis=0)
    centre = pts.mean(axis=0)
    return BacktrackSegment(
        pixels=pixels,
        cluster_ids=np.unique(cluster_ids[rows]),
        extent_m=(float(extent[0]), float(extent[1]), float(extent[2])),
        centroid=(float(centre[0]), float(centre[1]), float(centre[2])),
    )


def _map_points(
    depth_m: np.ndarray, pixels: np.ndarray, intrinsics: tuple[float, float, float, float],
    pose: np.ndarray,
) -> np.ndarray:  # fmt: skip
    """Map-frame points of those of ``pixels`` with a depth reading over 0.1 m (the points
    ``backproject`` gives them)."""
    fx, fy, cx, cy = intrinsics
    z = depth_m.reshape(-1)[pixels].astype(np.float64)
    keep = np.isfinite(z) & (z > 0.1)
    v_int, u_int = np.divmod(pixels[keep], depth_m.shape[1])
    z = z[keep]
    cam = np.empty((z.size, 3))
    cam[:, 0] = (u_int.astype(np.float64) - cx) * z / fx
    cam[:, 1] = (v_int.astype(np.float64) - cy) * z / fy
    cam[:, 2] = z
    return cam @ pose[:3, :3].T + pose[:3, 3]
