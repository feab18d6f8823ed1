"""2-D convex polygons in the map's x-y plane: hulls, areas, containment, overlap."""

from __future__ import annotations

import cv2
import numpy as np


def convex_hull(xy: np.ndarray, *, max_points: int = 20000) -> np.ndarray:
    """Counter-clockwise convex hull (K, 2) of 2-D points."""
    pts = np.asarray(xy, dtype=np.float64)
    if len(pts) == 0:
        raise ValueError("xy must contain points")
    if len(pts) > max_points:  # the hull of a subsample plus the extremes is the same hull
        step = len(pts) // max_points + 1
        extremes = pts[
            [pts[:, 0].argmin(), pts[:, 0].argmax(), pts[:, 1].argmin(), pts[:, 1].argmax()]
        ]
        pts = np.vstack([pts[::step], extremes])
    hull = cv2.convexHull(pts.astype(np.float32)).reshape(-1, 2).astype(np.float64)
    if signed_area(hull) < 0:
        hull = hull[::-1]
    return hull


def signed_area(poly: np.ndarray) -> float:
    x, y = poly[:, 0], poly[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))


def hull_area(poly: np.ndarray) -> float:
    return abs(signed_area(poly)) if len(poly) >= 3 else 0.0


def inside_convex(xy: np.ndarray, hull: np.ndarray, *, margin: float = 0.0) -> np.ndarray:
    """Which points lie inside a counter-clockwise convex polygon shrunk by ``margin``."""
    if len(hull) < 3:
        return np.zeros(len(xy), dtype=bool)
    inside = np.ones(len(xy), dtype=bool)
    nxt = np.roll(hull, -1, axis=0)
    for a, b in zip(hull, nxt, strict=True):
        edge = b - a
        length = float(np.hypot(*edge))
        if length == 0:
            continue
        cross = edge[0] * (xy[:, 1] - a[1]) - edge[1] * (xy[:, 0] - a[0])
        inside &= cross >= margin * length
    return inside


def boundary_distance(xy: np.ndarray, poly: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Distance of each point to the nearest edge of a polygon (inside or outside), and
    that edge's index (edge i runs from vertex i to vertex i + 1)."""
    xy = np.asarray(xy, dtype=np.float64)
    if len(poly) < 2 or not len(xy):
        return np.full(len(xy), np.inf), np.full(len(xy), -1, dtype=np.int64)
    a = np.asarray(poly, dtype=np.float64)
    ab = np.roll(a, -1, axis=0) - a
    length2 = np.maximum((ab**2).sum(axis=1), 1e-18)
    rel = xy[:, None, :] - a[None, :, :]  # (N, E, 2)
    t = np.clip((rel * ab[None]).sum(axis=2) / length2[None], 0.0, 1.0)
    d = np.hypot(*np.moveaxis(rel - t[..., None] * ab[None], 2, 0))
    nearest = d.argmin(axis=1)
    return d[np.arange(len(xy)), nearest], nearest


def intersection_area(a: np.ndarray, b: np.ndarray) -> float:
    """Area of the intersection of two convex polygons."""
    if len(a) < 3 or len(b) < 3:
        return 0.0
    area, _ = cv2.intersectConvexConvex(a.astype(np.float32), b.astype(np.float32))
    return float(max(area, 0.0))


def hulls_overlap(a: np.ndarray, b: np.ndarray) -> bool:
    """Mason 2014 Sec. VI-A pre-filter: do the 2-D convex hulls overlap at all?"""
    if len(a) < 3 or len(b) < 3:
        return False
    amin, amax = a.min(axis=0), a.max(axis=0)
    bmin, bmax = b.min(axis=0), b.max(axis=0)
    if (amax < bmin).any() or (bmax < amin).any():
        return False
    return intersection_area(a, b) > 0.0


def expand_hull(hull: np.ndarray, margin: float) -> np.ndarray:
    """The hull grown by ``margin`` in every direction (Minkowski sum with an octagon)."""
    if margin <= 0:
        return hull
    angles = np.linspace(0, 2 * np.pi, 8, endpoint=False)
    ring = margin * np.stack([np.cos(angles), np.sin(angles)], axis=1)
    return convex_hull((hull[:, None, :] + ring[None, :, :]).reshape(-1, 2))
