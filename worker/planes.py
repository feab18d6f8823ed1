"""Horizontal supporting planes (Mason 2014 Sec. V, after Trevor et al.): detection in one
frame and merging into the map's global plane state (same height, overlapping hull).

A plane is a height at an anchor point plus its fitted normal, so a surface a little off
level keeps its height above it everywhere (``plane_z``). Departure from a flat height per
plane: the real kitchen table (7-Scenes) rises 2.5 cm a metre in the map frame (1.6 cm
between y = 1.3 and 2.0 m), and its far part stood 1-2 cm above one flat height, so
pieces of the table top became objects and their instances' sightings lay up to 0.9 m
apart."""

from __future__ import annotations

from dataclasses import dataclass, replace

import cv2
import numpy as np

from worker.geometry import column_bounds, finite3
from worker.polygons import convex_hull, hull_area, hulls_overlap, inside_convex

#: The height of a merged plane follows new observations with at most this weight cap.
MAX_HEIGHT_WEIGHT = 200_000


@dataclass(frozen=True)
class PlaneObservation:
    """A horizontal plane patch seen in one frame."""

    height: float  # map z of the surface, metres
    normal: np.ndarray  # (3,) unit, z up
    hull: np.ndarray  # (K, 2) convex hull of the inliers' x, y (counter-clockwise)
    area: float  # hull area, m^2
    point_count: int
    pixels: np.ndarray  # flat pixel indices of the inliers
    anchor: np.ndarray | None = None  # (2,) x, y where the surface is at ``height``


@dataclass(frozen=True)
class PlaneState:
    """One supporting plane of the global plane state of a map."""

    id: int
    height: float
    normal: np.ndarray
    hull: np.ndarray
    area: float
    support: int  # points observed, for weighting
    observations: int = 1
    is_floor: bool = False
    #: (2,) x, y where the surface is at ``height``; None: level (planes stored before)
    anchor: np.ndarray | None = None


#: A fitted tilt beyond this is not trusted for heights (noise on a small patch); the
#: plane is then taken as level. Detection admits normals up to 10 degrees.
MAX_TILT_DEG = 5.0


def plane_z(plane: PlaneState | PlaneObservation, xy: np.ndarray) -> np.ndarray:
    """Height of the plane's surface at map points ``xy`` (N, 2): through ``height`` at the
    anchor, perpendicular to the normal."""
    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    n = plane.normal
    if plane.anchor is None or n[2] < np.cos(np.radians(MAX_TILT_DEG)):
        return np.full(len(xy), plane.height)
    return plane.height - ((xy - plane.anchor) @ n[:2]) / n[2]


def _anchor(plane: PlaneState | PlaneObservation) -> np.ndarray:
    """Where the plane is at its height; the hull's mean point for one stored without."""
    return plane.anchor if plane.anchor is not None else plane.hull.mean(axis=0)


def detect_horizontal_planes(
    points: np.ndarray,
    normals: np.ndarray,
    depth_m: np.ndarray,
    *,
    max_tilt_deg: float = 10.0,
    bin_m: float = 0.01,
    tolerance_m: float = 0.015,
    min_points: int = 2000,
    min_extent_m: float = 0.15,
    min_length_m: float = 0.4,
) -> list[PlaneObservation]:
    """Planes whose normals are within ``max_tilt_deg`` of +z, by height histogram peaks,
    split into image-connected patches of at least ``min_points`` inliers.

    Parameters
    ----------
    points, normals : (H, W, 3) map-frame points and unit normals (NaN where invalid)
    depth_m : (H, W) camera depth of each pixel, for the noise-dependent plane thickness
    tolerance_m : base half-thickness of a plane; grows with the sensor noise at range
    min_extent_m, min_length_m : a patch must be at least this wide and this long (the top
        of a carton is horizontal too, but it is an object, not a supporting surface)
    """
    h, w, _ = points.shape
    nz = normals[..., 2]
    with np.errstate(invalid="ignore"):
        candidate = np.isfinite(nz) & (nz > np.cos(np.radians(max_tilt_deg)))
    z = points[..., 2]
    zc = z[candidate]
    if zc.size < min_points:
        return []
    lo = np.floor(zc.min() / bin_m) * bin_m
    counts, edges = np.histogram(zc, bins=np.arange(lo, zc.max() + 2 * bin_m, bin_m))
    smooth = np.convolve(counts, [1, 2, 1], mode="same") / 4.0
    peaks = [
        i
        for i in range(len(smooth))
        if smooth[i] >= min_points / 4
        and smooth[i] >= (smooth[i - 1] if i > 0 else 0)
        and smooth[i] > (smooth[i + 1] if i + 1 < len(smooth) else 0)
    ]
    peaks.sort(key=lambda i: -smooth[i])
    taken = np.zeros((h, w), dtype=bool)
    margin = 2.0 * depth_sigma_m(depth_m)  # thicker planes where the sensor is noisier
    found: list[PlaneObservation] = []
    kernel = np.ones((3, 3), np.uint8)
    for i in peaks:
        centre = 0.5 * (edges[i] + edges[i + 1])
        band = candidate & ~taken & (np.abs(z - centre) < tolerance_m * 2)
        if band.sum() < min_points:
            continue
        # refine the height on the band, then take the inliers around it
        height0 = float(np.median(z[band]))
        inliers = candidate & ~taken & (np.abs(z - height0) < tolerance_m + margin)
        inliers = _refit_inliers(points, inliers, candidate & ~taken, tolerance_m + margin)
        mask = cv2.morphologyEx(inliers.astype(np.uint8), cv2.MORPH_CLOSE, kernel) & inliers
        n, labels, stats, _ = cv2.connectedComponentsWithStats(
            mask.astype(np.uint8), connectivity=8
        )
        flat_labels = labels.reshape(-1)
        parts = [
            np.flatnonzero(flat_labels == label)
            for label in range(1, n)
            if stats[label, cv2.CC_STAT_AREA] >= min_points
        ]
        for pix in join_bridged(parts, points, height0, tolerance_m=tolerance_m):
            obs = _fit(points.reshape(-1, 3)[pix], pix, min_extent_m, min_length_m)
            if obs is not None:
                found.append(obs)
                taken.reshape(-1)[pix] = True
    return found


def join_bridged(
    parts: list[np.ndarray],
    points: np.ndarray,
    height: float,
    *,
    tolerance_m: float = 0.015,
    below_m: float = 0.03,
    max_below: float = 0.02,
) -> list[np.ndarray]:
    """Join patches of one height band (flat pixel indices) that are one surface seen
    around the things standing on it: objects cut a table's image into pieces, and each
    piece alone is narrower than a supporting plane. Two patches are joined when, of the
    frame's points over the hull of their union but on neither, at most ``max_below`` lie
    more than ``below_m`` under the plane: a surface goes on under what stands on it,
    while the gap between two tables or shelf boards shows the floor or a board below."""
    if len(parts) < 2:
        return parts
    flat = points.reshape(-1, 3)
    on_any = np.zeros(len(flat), dtype=bool)
    for p in parts:
        on_any[p] = True
    step = max(1, len(flat) // 40000)  # a share: every step-th pixel does
    sample = np.arange(0, len(flat), step)
    sample = sample[~on_any[sample]]
    rest = flat[sample]
    rest = rest[finite3(rest)]
    hulls = [convex_hull(flat[p, :2]) for p in parts]
    pairs = []
    for i in range(len(parts)):
        for j in range(i + 1, len(parts)):
            union = convex_hull(np.vstack([hulls[i], hulls[j]]))
            lo, hi = union.min(axis=0), union.max(axis=0)
            box = rest[(rest[:, 0] >= lo[0]) & (rest[:, 0] <= hi[0])
                       & (rest[:, 1] >= lo[1]) & (rest[:, 1] <= hi[1])]  # fmt: skip
            between = box[inside_convex(box[:, :2], union)]
            if len(between) and np.mean(between[:, 2] < height - below_m) <= max_below:
                pairs.append((i, j))
    if not pairs:
        return parts
    group = _components(len(parts), pairs)
    return [np.sort(np.concatenate([p for p, g in zip(parts, group, strict=True) if g == k]))
            for k in sorted(set(group))]  # fmt: skip


def _components(n: int, pairs: list[tuple[int, int]]) -> list[int]:
    """Connected components of a small graph (union-find), labelled by their first node."""
    parent = list(range(n))

    def root(a: int) -> int:
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    for a, b in pairs:
        ra, rb = root(a), root(b)
        if ra != rb:
            parent[max(ra, rb)] = min(ra, rb)
    return [root(a) for a in range(n)]


def _refit_inliers(
    points: np.ndarray, inliers: np.ndarray, allowed: np.ndarray, tolerance: np.ndarray
) -> np.ndarray:
    """The inliers again around a plane fitted to them, when it is off level by less than
    ``MAX_TILT_DEG``: a flat band misses the far end of a slightly tilted table."""
    pts = points[inliers]
    if len(pts) < 3:
        return inliers
    centre = pts.mean(axis=0)
    design = np.column_stack([pts[:, :2] - centre[:2], np.ones(len(pts))])
    coef, *_ = np.linalg.lstsq(design, pts[:, 2], rcond=None)
    if np.hypot(coef[0], coef[1]) > np.tan(np.radians(MAX_TILT_DEG)):
        return inliers
    fitted = (
        coef[2] + (points[..., 0] - centre[0]) * coef[0] + (points[..., 1] - centre[1]) * coef[1]
    )
    with np.errstate(invalid="ignore"):
        return allowed & (np.abs(points[..., 2] - fitted) < tolerance)


def depth_sigma_m(depth_m: np.ndarray) -> np.ndarray:
    """Axial noise of a Kinect-class sensor at each depth (Nguyen et al. 2012); 0 if invalid."""
    with np.errstate(invalid="ignore"):
        sigma = 0.0012 + 0.0019 * np.maximum(depth_m - 0.4, 0.0) ** 2
    return np.nan_to_num(sigma, nan=0.0)


def _fit(
    pts: np.ndarray, pixels: np.ndarray, min_extent_m: float, min_length_m: float
) -> PlaneObservation | None:
    xy = pts[:, :2]
    design = np.column_stack([xy, np.ones(len(pts))])
    coef, *_ = np.linalg.lstsq(design, pts[:, 2], rcond=None)
    normal = np.array([-coef[0], -coef[1], 1.0])
    normal /= np.linalg.norm(normal)
    step = max(1, len(xy) // 4000)
    (_, _), (a, b), _ = cv2.minAreaRect(xy[::step].astype(np.float32))
    if min(a, b) < min_extent_m or max(a, b) < min_length_m:
        return None
    hull = convex_hull(xy)
    anchor = xy.mean(axis=0)
    return PlaneObservation(
        height=float(coef[0] * anchor[0] + coef[1] * anchor[1] + coef[2]),  # the fit's z there
        normal=normal,
        hull=hull,
        area=hull_area(hull),
        point_count=len(pts),
        pixels=pixels,
        anchor=anchor,
    )


def matching_planes(
    obs: PlaneObservation, planes: list[PlaneState], *, height_tolerance_m: float = 0.03
) -> list[PlaneState]:
    """Planes of the global state this observation belongs to: same height (where the
    observation was seen), hulls overlap."""
    at = _anchor(obs)
    return [
        p
        for p in planes
        if abs(float(plane_z(p, at)[0]) - obs.height) <= height_tolerance_m
        and hulls_overlap(p.hull, obs.hull)
    ]


def merge_observation(plane: PlaneState, obs: PlaneObservation) -> PlaneState:
    """Grow a plane by an observation: hull of the union, support-weighted height/normal."""
    w_old = min(plane.support, MAX_HEIGHT_WEIGHT)
    w_new = obs.point_count
    # the weighted mean of two points of one plane lies on it: height at the mean anchor
    anchor = (_anchor(plane) * w_old + _anchor(obs) * w_new) / (w_old + w_new)
    height = (plane.height * w_old + obs.height * w_new) / (w_old + w_new)
    normal = plane.normal * w_old + obs.normal * w_new
    hull = convex_hull(np.vstack([plane.hull, obs.hull]))
    return replace(
        plane,
        anchor=anchor,
        height=float(height),
        normal=normal / np.linalg.norm(normal),
        hull=hull,
        area=hull_area(hull),
        support=plane.support + obs.point_count,
        observations=plane.observations + 1,
    )


def merge_planes(survivor: PlaneState, other: PlaneState) -> PlaneState:
    """Join two planes of the global state that turned out to be one."""
    w1, w2 = min(survivor.support, MAX_HEIGHT_WEIGHT), min(other.support, MAX_HEIGHT_WEIGHT)
    hull = convex_hull(np.vstack([survivor.hull, other.hull]))
    normal = survivor.normal * w1 + other.normal * w2
    return replace(
        survivor,
        anchor=(_anchor(survivor) * w1 + _anchor(other) * w2) / (w1 + w2),
        height=float((survivor.height * w1 + other.height * w2) / (w1 + w2)),
        normal=normal / np.linalg.norm(normal),
        hull=hull,
        area=hull_area(hull),
        support=survivor.support + other.support,
        observations=survivor.observations + other.observations,
    )


def xy_bounds(xyz: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """(min, max) of the points' x and y; None when there are none or some are not finite.

    A map holds every plane the robot has seen (12 on the office world, and it grows with
    the building) and a frame sees one to three of them: a plane whose box misses these
    bounds holds none of the points and is skipped before the passes over every point,
    so a frame's cost does not grow with the map (the same segments on the office frames;
    the time saved there, about a millisecond a frame, is within the noise)."""
    if not len(xyz):
        return None
    lo, hi = column_bounds(xyz[:, :2])
    return (lo, hi) if np.isfinite(lo).all() and np.isfinite(hi).all() else None


def boxes_meet(lo_a: np.ndarray, hi_a: np.ndarray, lo_b: np.ndarray, hi_b: np.ndarray) -> bool:
    """Whether two closed axis-aligned boxes share a point."""
    return bool(np.all(lo_a <= hi_b) and np.all(lo_b <= hi_a))


def supporting_plane_index(
    xyz: np.ndarray,
    planes: list[PlaneState],
    *,
    margin_m: float = 0.02,
    max_height_m: float = 0.7,
) -> tuple[np.ndarray, np.ndarray]:
    """For each point, the index (into ``planes``) of the highest plane below it whose hull
    (shrunk by ``margin_m``) contains it, within ``max_height_m``; -1 for none.

    Returns (plane index per point, height above that plane)."""
    best = np.full(len(xyz), -1, dtype=np.int64)
    above = np.full(len(xyz), np.nan)
    x, y, z = xyz[:, 0], xyz[:, 1], xyz[:, 2]
    order = sorted(range(len(planes)), key=lambda i: planes[i].height)
    bounds = xy_bounds(xyz)
    for i in order:  # ascending: a higher plane overrides a lower one
        plane = planes[i]
        lo, hi = plane.hull.min(axis=0) + margin_m, plane.hull.max(axis=0) - margin_m
        if bounds is not None and not boxes_meet(lo, hi, *bounds):
            continue  # no point in its box: skipped before the passes over every point
        idx = np.flatnonzero((x >= lo[0]) & (x <= hi[0]) & (y >= lo[1]) & (y <= hi[1]))
        if not len(idx):
            continue
        dz = z[idx] - plane_z(plane, xyz[idx, :2])  # heights only inside the hull's box
        keep = (dz > -0.05) & (dz <= max_height_m)
        idx, dz = idx[keep], dz[keep]
        if not len(idx):
            continue
        inside = inside_convex(xyz[idx, :2], plane.hull, margin=margin_m)
        best[idx[inside]] = i
        above[idx[inside]] = dz[inside]
    return best, above
