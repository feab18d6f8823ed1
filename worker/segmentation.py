"""Segments (Mason 2014 Sec. V): points above a supporting plane and inside its hull,
masked by depth discontinuities and by large planes of other orientations, as connected
components in the image; components with too few points or larger than the size limit
(0.7 m, Mason 2012) are dropped, and so are components that do not rest on their plane
(floating noise, the underside of a shelf board seen from below)."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from worker.planes import PlaneState, depth_sigma_m, supporting_plane_index


@dataclass(frozen=True)
class SegmentMask:
    pixels: np.ndarray  # flat pixel indices (v * width + u), sorted
    plane: int  # index into the planes given to segment_frame
    height_m: float  # top of the segment above its plane


def depth_edges(depth_m: np.ndarray, *, base_m: float = 0.01, sigmas: float = 3.0) -> np.ndarray:
    """Pixels next to a depth jump larger than ``base_m`` plus ``sigmas`` times the noise of
    a depth difference (sqrt(2) sigma of the sensor); invalid pixels count as edges."""
    d = np.where(np.isfinite(depth_m) & (depth_m > 0), depth_m, np.nan)
    threshold = base_m + sigmas * np.sqrt(2.0) * depth_sigma_m(np.nan_to_num(d, nan=0.0))
    edges = ~np.isfinite(d)
    for axis in (0, 1):
        diff = np.abs(np.diff(d, axis=axis))
        with np.errstate(invalid="ignore"):
            if axis == 0:
                jump = diff > np.minimum(threshold[1:, :], threshold[:-1, :])
                jump |= ~np.isfinite(diff)
                edges[1:, :] |= jump
                edges[:-1, :] |= jump
            else:
                jump = diff > np.minimum(threshold[:, 1:], threshold[:, :-1])
                jump |= ~np.isfinite(diff)
                edges[:, 1:] |= jump
                edges[:, :-1] |= jump
    return edges


def vertical_structures(
    points: np.ndarray,
    normals: np.ndarray,
    *,
    min_extent_m: float = 0.7,
    max_tilt_deg: float = 20.0,
    max_normal_change_deg: float = 15.0,
    max_step_m: float = 0.03,
) -> np.ndarray:
    """Pixels on near-vertical smooth surfaces larger than ``min_extent_m`` (walls, shelf
    panels, cupboard doors): Mason masks "planes of all orientations" before segmenting.

    Near-vertical pixels are split where neighbouring normals turn by more than
    ``max_normal_change_deg`` or the surface jumps by more than ``max_step_m``; a connected
    piece that spans more than ``min_extent_m`` is a structure, not an object."""
    h, w, _ = points.shape
    with np.errstate(invalid="ignore"):
        vertical = np.isfinite(normals).all(axis=2) & (
            np.abs(normals[..., 2]) < np.sin(np.radians(max_tilt_deg))
        )
    cos_turn = np.cos(np.radians(max_normal_change_deg))
    broken = np.zeros((h, w), dtype=bool)
    for dv, du in ((0, 1), (1, 0)):
        a = (slice(0, h - dv), slice(0, w - du))
        b = (slice(dv, h), slice(du, w))
        both = vertical[a] & vertical[b]
        with np.errstate(invalid="ignore"):
            turn = np.sum(normals[a] * normals[b], axis=2) < cos_turn
            step = np.linalg.norm(points[a] - points[b], axis=2) > max_step_m
        split = both & (turn | step)
        broken[a] |= split
        broken[b] |= split
    core = (vertical & ~broken).astype(np.uint8)
    count, labels = cv2.connectedComponents(core, connectivity=4)
    if count <= 1:
        return np.zeros((h, w), dtype=bool)
    flat = labels.reshape(-1)
    idx = np.flatnonzero(flat > 0)
    lab = flat[idx]
    pts = points.reshape(-1, 3)[idx]
    lo = np.full((count, 3), np.inf)
    hi = np.full((count, 3), -np.inf)
    for axis in range(3):
        np.minimum.at(lo[:, axis], lab, pts[:, axis])
        np.maximum.at(hi[:, axis], lab, pts[:, axis])
    extent = hi - lo
    big = (np.hypot(extent[:, 0], extent[:, 1]) > min_extent_m) | (extent[:, 2] > min_extent_m)
    big[0] = False
    mask = big[labels]
    # give back the split lines inside a structure
    return cv2.dilate(mask.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool) & vertical


def segment_frame(
    points: np.ndarray,
    depth_m: np.ndarray,
    planes: list[PlaneState],
    *,
    exclude: np.ndarray | None = None,
    min_points: int = 200,
    max_extent_m: float = 0.7,
    min_height_m: float = 0.02,
    min_above_m: float = 0.01,
    noise_sigmas: float = 2.5,
    plane_margin_m: float = 0.03,
    max_base_m: float = 0.03,
) -> list[SegmentMask]:
    """Segments of one frame over the map's supporting planes (floors excluded by the caller).

    Parameters
    ----------
    points : (H, W, 3) map-frame points, NaN where invalid
    depth_m : (H, W) camera depth, for the noise-aware height threshold and depth edges
    planes : supporting planes; a point belongs to the highest one below it containing it
    min_points : smallest component kept
    max_extent_m : components wider, deeper or taller than this are not objects
    min_height_m : a component must reach this far above its plane
    min_above_m, noise_sigmas : a point is "above" its plane when higher than
        max(min_above_m, noise_sigmas * sigma(depth))
    plane_margin_m : the plane hull is shrunk by this much (walls behind a table)
    exclude : (H, W) pixels that belong to structures (see ``vertical_structures``)
    max_base_m : the lowest points of a segment must be this close to its plane (plus the
        noise threshold): objects rest on their supporting surface
    """
    if not planes:
        return []
    h, w, _ = points.shape
    flat = points.reshape(-1, 3)
    valid = np.isfinite(flat).all(axis=1)
    idx = np.flatnonzero(valid)
    plane_idx, above = supporting_plane_index(
        flat[idx], planes, margin_m=plane_margin_m, max_height_m=max_extent_m
    )
    threshold = np.maximum(min_above_m, noise_sigmas * depth_sigma_m(depth_m.reshape(-1)[idx]))
    with np.errstate(invalid="ignore"):
        keep = (plane_idx >= 0) & (above > threshold)
    candidate = np.zeros(h * w, dtype=bool)
    candidate[idx[keep]] = True
    plane_of = np.full(h * w, -1, dtype=np.int64)
    plane_of[idx] = plane_idx
    height_of = np.full(h * w, np.nan)
    height_of[idx] = above
    candidate &= ~depth_edges(depth_m).reshape(-1)
    if exclude is not None:
        candidate &= ~exclude.reshape(-1)

    n, labels = cv2.connectedComponents(candidate.reshape(h, w).astype(np.uint8), connectivity=8)
    flat_labels = labels.reshape(-1)
    order = np.argsort(flat_labels, kind="stable")
    counts = np.bincount(flat_labels, minlength=n)
    starts = np.concatenate([[0], np.cumsum(counts)])
    segments = []
    for label in range(1, n):
        if counts[label] < min_points:
            continue
        pix = order[starts[label] : starts[label + 1]]
        pts = flat[pix]
        extent = pts.max(axis=0) - pts.min(axis=0)
        plane = int(np.bincount(plane_of[pix][plane_of[pix] >= 0]).argmax())
        top = float(np.nanmax(pts[:, 2]) - planes[plane].height)
        if max(extent[0], extent[1], top) > max_extent_m or top < min_height_m:
            continue
        base = float(np.percentile(height_of[pix], 5))
        if base > max_base_m + float(np.median(threshold)):
            continue  # floating: noise, or a surface seen from below
        segments.append(SegmentMask(np.sort(pix), plane, top))
    return segments
