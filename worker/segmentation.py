"""Segments (Mason 2014 Sec. V): points above a supporting plane and inside its hull, not on
a depth edge or a large plane of another orientation, as connected components in the
image, cut further so that touching and stacked objects come apart: at concave creases
(``worker.convexity``, LCCP), above the small horizontal surfaces other objects rest on
(``worker.stacking``) and at the valleys between objects of one height side by side
(``worker.tops``). Components with too few points, larger than 0.7 m (Mason 2012), that
are furniture (shelf panels, strips, plates, pieces along a hull's edge) or that rest on
nothing (floating noise, a board's underside) are dropped.

Departures from the paper (each measured: docs/benchmarks.md) are named where they are
made: far-side depth edges and vessels joined to their insides (``merge_nested``), bases
hidden by occluders or resting on other objects, the furniture rules, objects in front of
a hull's near edge (``reach_from_camera_side``), and outlines that take back the depth
edges' marks on their side (``reclaim_marks``)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace

import cv2
import numpy as np

from worker.clustering.graph import components
from worker.descriptors import pixel_box
from worker.geometry import column_bounds, dot3, finite3, norm3
from worker.planes import (
    PlaneState,
    boxes_meet,
    depth_sigma_m,
    plane_z,
    supporting_plane_index,
    xy_bounds,
)
from worker.polygons import boundary_distance, convex_hull, inside_convex

#: How far a tilted plane's surface may lie from its height at the anchor over its hull
#: (``plane_z``), for the coarse height filters.
TILT_SLACK_M = 0.1


@dataclass(frozen=True)
class SegmentMask:
    pixels: np.ndarray  # flat pixel indices (v * width + u), sorted
    plane: int  # index into the planes given to segment_frame
    height_m: float  # top of the segment above its plane
    # the pixels with the depth edges' marks on its side of them (``reclaim_marks``), sorted:
    # its visible outline; None: the pixels
    outline: np.ndarray | None = None


#: how many pixels deep into the far side of a depth jump its mark goes (``depth_edges``)
MARK_DEPTH_PX = 2


def jump_threshold_m(
    depth_m: np.ndarray, *, base_m: float = 0.01, sigmas: float = 3.0
) -> np.ndarray:
    """Per pixel, the least depth difference to a neighbour that is a jump: ``base_m`` plus
    ``sigmas`` times the noise of a depth difference (sqrt(2) sigma of the sensor) at that
    depth (0 or NaN: no reading)."""
    return base_m + sigmas * np.sqrt(2.0) * depth_sigma_m(np.nan_to_num(depth_m, nan=0.0))


def depth_edges(
    depth_m: np.ndarray,
    *,
    base_m: float = 0.01,
    sigmas: float = 3.0,
    far_side_only: bool = False,
    far_width: int = MARK_DEPTH_PX,
) -> np.ndarray:
    """Pixels next to a depth jump larger than ``base_m`` plus ``sigmas`` times the noise of
    a depth difference (sqrt(2) sigma of the sensor); invalid pixels count as edges.

    With ``far_side_only`` only the farther pixel of a jump is marked: the nearer one is the
    occluding contour and belongs to its surface, so thin near parts (a mug's rim, a bowl's
    lip) keep joining the object's front to its inside. The mark is ``far_width`` pixels
    deep into the far side: one pixel leaks where noise makes a small jump flicker around
    the threshold (two objects a few centimetres apart in depth). Label the rest with
    4-connectivity so that a diagonal mark still separates."""
    d = np.where(np.isfinite(depth_m) & (depth_m > 0), depth_m, np.nan)
    threshold = jump_threshold_m(d, base_m=base_m, sigmas=sigmas)
    edges = ~np.isfinite(d)
    for axis in (0, 1):
        lo = (slice(None, -1), slice(None)) if axis == 0 else (slice(None), slice(None, -1))
        hi = (slice(1, None), slice(None)) if axis == 0 else (slice(None), slice(1, None))
        diff = d[hi] - d[lo]
        with np.errstate(invalid="ignore"):
            jump = np.abs(diff) > np.minimum(threshold[hi], threshold[lo])
            if far_side_only:
                away = np.zeros_like(edges)  # marks moving to higher indices
                back = np.zeros_like(edges)  # marks moving to lower indices
                away[hi] = jump & (diff > 0)
                back[lo] = jump & (diff < 0)
                edges |= away | back
                for _ in range(far_width - 1):  # widen the mark into the far side
                    step_away, step_back = np.zeros_like(edges), np.zeros_like(edges)
                    step_away[hi], step_back[lo] = away[lo], back[hi]
                    away, back = step_away, step_back
                    edges |= away | back
            else:
                jump |= ~np.isfinite(diff)
                edges[hi] |= jump
                edges[lo] |= jump
    return edges


def vertical_structures(
    points: np.ndarray,
    normals: np.ndarray,
    *,
    min_extent_m: float = 0.7,
    max_tilt_deg: float = 20.0,
    max_normal_change_deg: float = 15.0,
    max_step_m: float = 0.03,
    grow_px: int = 10,
    plane_tol_m: float = 0.015,
) -> np.ndarray:
    """Pixels on near-vertical smooth surfaces larger than ``min_extent_m`` (walls, shelf
    panels, cupboard doors): Mason masks "planes of all orientations" before segmenting.

    Near-vertical pixels are split where neighbouring normals turn by more than
    ``max_normal_change_deg`` or the surface jumps by more than ``max_step_m``; a connected
    piece that spans more than ``min_extent_m`` is a structure, not an object. With
    ``grow_px``, pixels within that many pixels of a structure's image box that lie within
    ``plane_tol_m`` of its fitted plane are structure too."""
    h, w, _ = points.shape
    with np.errstate(invalid="ignore"):
        vertical = finite3(normals) & (np.abs(normals[..., 2]) < np.sin(np.radians(max_tilt_deg)))
    cos_turn = np.cos(np.radians(max_normal_change_deg))
    broken = np.zeros((h, w), dtype=bool)
    for dv, du in ((0, 1), (1, 0)):
        a = (slice(0, h - dv), slice(0, w - du))
        b = (slice(dv, h), slice(du, w))
        both = vertical[a] & vertical[b]
        with np.errstate(invalid="ignore"):
            turn = dot3(normals[a], normals[b]) < cos_turn
            step = norm3(points[a] - points[b]) > max_step_m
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
    mask = cv2.dilate(mask.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool) & vertical
    if grow_px > 0:
        mask |= _on_structure_planes(points, labels, np.flatnonzero(big), grow_px, plane_tol_m)
    return mask


def _on_structure_planes(
    points: np.ndarray, labels: np.ndarray, structures: np.ndarray, grow_px: int, tol_m: float
) -> np.ndarray:
    """Pixels near a structure in the image that lie on its fitted plane: the strip of wall
    just above a table, where smoothed normals blend the two surfaces and are not vertical."""
    h, w, _ = points.shape
    out = np.zeros((h, w), dtype=bool)
    for label in structures:
        v, u = np.nonzero(labels == label)
        sample = points[v, u][:: max(1, len(v) // 2000)]
        centre = sample.mean(axis=0)
        normal = np.linalg.svd(sample - centre, full_matrices=False)[2][-1]
        v0, v1 = max(v.min() - grow_px, 0), min(v.max() + grow_px + 1, h)
        u0, u1 = max(u.min() - grow_px, 0), min(u.max() + grow_px + 1, w)
        window = points[v0:v1, u0:u1]
        with np.errstate(invalid="ignore"):
            out[v0:v1, u0:u1] |= np.abs((window - centre) @ normal) < tol_m
    return out


def reaches_plane_above(
    pts: np.ndarray,
    plane: int,
    planes: list[PlaneState],
    *,
    reach_m: float = 0.07,
    min_edge_m: float = 0.15,
    min_tall_m: float = 0.2,
    near_m: float = 0.5,
) -> bool:
    """Whether a component's top meets the underside of a higher supporting plane over it:
    the side panel of a shelf between two boards, not an object standing on the lower one.
    ``reach_m`` covers a board's thickness and the noise.

    The board's hull need not be known over the component when the component is tall
    (``min_tall_m``) and its top is a level edge at least ``min_edge_m`` long, within
    ``near_m`` of that hull: a camera about level with a shelf's top board sees the board
    nearly edge-on and never over its whole depth, so the back and side panels that rise
    from the board below to 5 cm past it end beside no known part of it. Office world (192
    frames, in-process): 14 of the 97 segments that matched no object were such panels of
    one shelf's upper compartment; none that matched an object is dropped (segmentation
    precision 0.924 -> 0.934, recall 0.948 either way)."""
    top = float(np.nanmax(pts[:, 2]))
    upper = pts[pts[:, 2] >= top - 0.03, :2]
    level = pts[pts[:, 2] >= top - 0.02, :2]
    edge = float(np.hypot(*(level.max(axis=0) - level.min(axis=0))))
    cut_off = top - float(np.nanmin(pts[:, 2])) >= min_tall_m and edge >= min_edge_m
    here = upper.mean(axis=0)
    own = float(plane_z(planes[plane], here)[0])
    for i, other in enumerate(planes):
        height = float(plane_z(other, here)[0])
        if i == plane or height <= own + reach_m:
            continue
        if height - reach_m <= top <= height + reach_m:
            if inside_convex(upper, other.hull, margin=-0.05).mean() > 0.5:
                return True
            if cut_off and len(other.hull) >= 3:
                centre = level.mean(axis=0, keepdims=True)
                inside = bool(inside_convex(centre, other.hull)[0])
                if inside or float(boundary_distance(centre, other.hull)[0][0]) <= near_m:
                    return True
    return False


def is_strip(extent: np.ndarray, *, max_thin_m: float = 0.05, min_long_m: float = 0.25) -> bool:
    """A component thin in two directions and long in the third: the edge of a panel or a
    board seen end-on (what shows of a shelf's back panel above its top board), not one of
    the compact objects that rest on surfaces."""
    e = np.sort(extent)
    return bool(e[1] < max_thin_m and e[2] > min_long_m)


def counted_edges(
    hull: np.ndarray,
    viewpoint: np.ndarray | None = None,
    confirm: tuple[np.ndarray, float] | None = None,
) -> np.ndarray:
    """Which edges of a counter-clockwise hull ``along_edge`` counts (edge i runs from
    vertex i to vertex i + 1). With the ``viewpoint``, not those that face the camera:
    the near edge of a plane seen in few frames is where the view ends (a mug at the bottom
    of the image), and the panels are at the back and the sides. With ``confirm`` (another
    hull, a distance), only those that run within that distance of the other hull's edge
    along their whole length."""
    hull = np.asarray(hull, dtype=np.float64)
    counted = np.ones(len(hull), dtype=bool)
    sides = np.roll(hull, -1, axis=0) - hull  # edge i, from vertex i to vertex i + 1
    if viewpoint is not None and len(hull) >= 3:
        to_camera = np.asarray(viewpoint, dtype=float)[:2] - hull
        counted &= sides[:, 0] * to_camera[:, 1] - sides[:, 1] * to_camera[:, 0] >= 0
    if confirm is not None:
        other, within_m = confirm
        steps = np.linspace(0.0, 1.0, 5)
        along = hull[:, None, :] + steps[None, :, None] * sides[:, None, :]
        d_other, _ = boundary_distance(along.reshape(-1, 2), np.asarray(other, dtype=np.float64))
        counted &= np.all(d_other.reshape(len(hull), len(steps)) <= within_m, axis=1)
    return counted


def along_edge(
    points: np.ndarray,
    hull: np.ndarray,
    counted: np.ndarray | None = None,
    *,
    band_m: float = 0.05,
    min_fraction: float = 0.8,
) -> bool:
    """Whether most of a component lies along the edge of its plane's hull: within
    ``band_m`` of a ``counted`` edge (``counted_edges``; all edges if None), either side,
    for ``min_fraction`` of its points. That is the furniture at a board's end: the tops
    of a shelf's side and back panels rising above its top board, or a panel piece between
    two boards. The hull is the union of the board as seen from many poses, so
    localization error grows it a few centimetres past the board, and the hull margin no
    longer keeps the panels out. Objects standing at an edge have most of their points
    farther in: on the office world this drops 19 of the 92 non-object segments and no
    object (precision 0.898 -> 0.911, recall 0.948 either way; mOSD unchanged; on the
    kitchen a chair's top rail behind the table). ``segment_frame`` also applies it,
    tighter (3 cm, 95%), to the plane as seen in the frame itself, where the board and the
    panel share one pose error, counting only the edges of that view that run within 10 cm
    (the pose error's reach) of the map hull's edge: elsewhere the view of the board ends
    at the image border or an occluder, not at the board's end (on the tiny world two cans
    there were lost without this). 6 more non-object segments and no object (precision
    0.916, recall 0.948). A book standing against a shelf's side panel, spine to the
    camera, is lost."""
    xy = points[:: max(1, len(points) // 256), :2]  # a fraction: a few hundred points do
    d, edge = boundary_distance(xy, np.asarray(hull, dtype=np.float64))
    near = d < band_m
    if counted is not None:
        near &= counted[edge]
    return bool(np.mean(near) >= min_fraction)


def footprint_sides(points: np.ndarray) -> tuple[float, float]:
    """(short, long) sides of the smallest rectangle around the points' x-y footprint."""
    _, (a, b), _ = cv2.minAreaRect(np.asarray(points[:, :2], dtype=np.float32))
    return (float(min(a, b)), float(max(a, b)))


def thin_from_above(
    pts: np.ndarray,
    sides: tuple[float, float],
    hull: np.ndarray,
    viewpoint: np.ndarray | None,
    *,
    max_thin_m: float = 0.03,
    min_long_m: float = 0.08,
    min_elevation_deg: float = 12.0,
    edge_m: float = 0.15,
) -> bool:
    """A thin piece (footprint under ``max_thin_m`` one way, ``min_long_m`` or more the
    other) seen from ``min_elevation_deg`` or more above its top, near its plane's hull edge
    (median distance ``edge_m``: the hull's overshoot with the pose error, and the panels'
    offsets): a panel top or a piece of a panel. Seen from above, a compact object shows its
    top face, so its footprint is as deep as the object; seen from lower, a book lying flat
    looks as thin as a panel top (on the office world, 9 segments of objects had such
    footprints, all seen from 11 degrees or less). Office (192 frames, in-process): 21 of
    the 83 segments that matched no object, and no object. A plate standing near a board's
    edge (a thin book, a tablet) is lost with them."""
    if viewpoint is None or len(hull) < 3:
        return False
    short, long = sides
    if short >= max_thin_m or long < min_long_m:
        return False
    top = float(np.nanmax(pts[:, 2]))
    reach = float(np.hypot(*(pts[:, :2].mean(axis=0) - np.asarray(viewpoint)[:2])))
    if np.degrees(np.arctan2(float(viewpoint[2]) - top, reach)) < min_elevation_deg:
        return False
    return float(np.median(boundary_distance(pts[:, :2], hull)[0])) <= edge_m


def is_plate(
    sides: tuple[float, float],
    tall: float,
    *,
    max_thin_m: float = 0.03,
    min_long_m: float = 0.30,
    min_tall_m: float = 0.10,
) -> bool:
    """A vertical plate: a footprint (``footprint_sides``) thin one way and long the other,
    and tall (the visible part of a shelf's back or side panel, cut off by the board above
    or the image edge, too small for ``vertical_structures``). Objects seen face-on look
    thin too, so only plates longer than the objects we expect on surfaces count: on the
    office world (192 frames) this drops 18 of the 110 non-object segments and no object
    (precision 0.885 -> 0.897, recall 0.946 either way; mOSD and the kitchen unchanged).
    Looser limits (4 cm thin, 25 cm long, 8 cm tall, axis-aligned extents) dropped 28, but
    would take a box seen face-on."""
    short, long = sides
    return bool(short < max_thin_m and long >= min_long_m and tall >= min_tall_m)


def nested_pairs(
    pieces: list[np.ndarray],
    flat_points: np.ndarray,
    flat_depth: np.ndarray,
    width: int,
    *,
    slack_m: float = 0.02,
    min_overlap: float = 0.25,
    max_holder_m: float = 0.35,
    viewpoint: np.ndarray | None = None,
    max_floor: float = 0.5,
    depth_factor: float = 1.3,
    max_overhang: float = 0.15,
) -> list[tuple[int, int]]:
    """(holder, held) index pairs where a piece joins a nearer one that holds it: the inside of
    a mug or bowl seen over its front rim, which the rim's depth jump cuts from the outside.
    Both: the farther piece's map-frame z range (widened by ``slack_m``) lies in the nearer
    one's (its top the 98th percentile), and the two touch in the image. Then either the
    farther piece is not bigger and ``min_overlap`` of its x-y box lies in the nearer one's,
    or, with the ``viewpoint``, it lies behind the nearer one across the line of sight
    (``_behind_within``: seen from the front, a vessel's outside covers only the front half
    of its footprint, so the x-y boxes may not overlap) and its lowest point is in the lower
    ``max_floor`` of the nearer one's height (a vessel's floor is seen near the table; a box
    standing behind another shows only its part above the front one), and its image columns
    lie within the nearer one's, give or take ``max_overhang`` of its width (an inside is
    seen over the rim, framed by the outside; a box behind a box shows on both sides of it,
    learn0). Objects side by side overlap in x-y only partly, one standing on another sits
    above it in z, and an object in front of a panel is nearer than the panel, so none of
    these is joined. The holder must be vessel-sized (``max_holder_m`` across in x-y): an
    object never joins a piece of furniture behind it (docs/benchmarks.md has the figures of
    each test). A piece joins at most one holder, the one whose x-y box covers most of it."""
    if len(pieces) < 2:
        return []
    lo = np.array([np.nanmin(flat_points[p], axis=0) for p in pieces])
    hi = np.array([np.nanmax(flat_points[p], axis=0) for p in pieces])
    # a holder's rim is its 98th percentile height: a few pixels of an object standing on
    # it, which a cut left in its piece, do not raise it over the object
    rim = np.array([np.nanpercentile(flat_points[p, 2], 98) for p in pieces])
    box = np.array([pixel_box(p, width) for p in pieces])  # exclusive upper ends
    depth = np.array([np.nanmedian(flat_depth[p]) for p in pieces])
    holder: dict[int, tuple[int, tuple[float, float]]] = {}  # held -> (holder, its fit)
    small = np.hypot(*(hi[:, :2] - lo[:, :2]).T) <= max_holder_m
    for a in np.flatnonzero(small):  # a holds, b is held
        for b in range(len(pieces)):
            if b == a or not depth[b] > depth[a]:
                continue
            within_z = lo[b, 2] >= lo[a, 2] - slack_m and hi[b, 2] <= rim[a] + slack_m
            touch = (  # the image boxes are at most 2 pixels apart
                box[b, 0] <= box[a, 2] + 1
                and box[a, 0] <= box[b, 2] + 1
                and box[b, 1] <= box[a, 3] + 1
                and box[a, 1] <= box[b, 3] + 1
            )
            if not (within_z and touch):
                continue
            over = np.clip(
                np.minimum(hi[a, :2], hi[b, :2]) - np.maximum(lo[a, :2], lo[b, :2]), 0, None
            )
            area_b = np.prod(np.maximum(hi[b, :2] - lo[b, :2], 1e-3))
            inside = len(pieces[b]) <= len(pieces[a]) and float(np.prod(over)) >= (
                min_overlap * area_b
            )
            if not inside and viewpoint is not None:
                floor = (lo[b, 2] - lo[a, 2]) / max(hi[a, 2] - lo[a, 2], 1e-3)
                spare = max_overhang * (box[a, 2] - box[a, 0])  # seen over the rim, so
                framed = box[b, 0] >= box[a, 0] - spare and box[b, 2] <= box[a, 2] + spare
                inside = framed and floor <= max_floor and _behind_within(
                    flat_points[pieces[a]], flat_points[pieces[b]], viewpoint,
                    min_overlap=min_overlap, slack_m=slack_m, depth_factor=depth_factor,
                )  # fmt: skip
            # an inside has one vessel: of two holders, the one whose x-y box covers more
            # of it (then the nearer in depth); a sliver held by two would chain them
            fit = (float(np.prod(over)) / area_b, -float(depth[b] - depth[a]))
            if inside and (b not in holder or fit > holder[b][1]):
                holder[b] = (int(a), fit)
    return sorted((a, b) for b, (a, _) in holder.items())


def is_panel_part(
    sides: tuple[float, float], *, max_thin_m: float = 0.03, min_long_m: float = 0.10
) -> bool:
    """A part cut at a concave crease (``worker.convexity``) that is thin one way and long
    the other in its footprint (``footprint_sides``): a panel or the top edge of one, freed
    from the panels it met at a shelf compartment's inside corners. The caller widens
    ``max_thin_m`` by the spread of the depth noise (+-2 sigma). An object cut from a pile
    shows its top to a camera above the table, so its footprint has depth."""
    short, long = sides
    return bool(short < max_thin_m and long >= min_long_m)


def merge_nested(pieces: list[np.ndarray], *args, **kwargs) -> list[np.ndarray]:
    """The pieces with every vessel's inside joined to its outside (``nested_pairs``)."""
    joins = nested_pairs(pieces, *args, **kwargs)
    groups: dict[int, list[np.ndarray]] = {}
    for label, p in zip(components(len(pieces), np.array(joins)), pieces, strict=True):
        groups.setdefault(int(label), []).append(p)
    return [np.concatenate(g) if len(g) > 1 else g[0] for g in groups.values()]


def _behind_within(
    near: np.ndarray,
    far: np.ndarray,
    viewpoint: np.ndarray,
    *,
    min_overlap: float,
    slack_m: float,
    depth_factor: float,
) -> bool:
    """Whether ``far`` lies behind ``near`` seen from ``viewpoint``, in horizontal
    coordinates along and across the line of sight to ``near``: ``min_overlap`` of its
    width across lies within ``near``'s, and it ends within ``depth_factor`` times
    ``near``'s width behind ``near``'s front (a round vessel is as deep as it is wide; its
    outside is seen a little narrower than it is)."""
    near, far = near[np.isfinite(near).all(axis=1), :2], far[np.isfinite(far).all(axis=1), :2]
    ahead = near.mean(axis=0) - np.asarray(viewpoint, dtype=float)[:2]
    ahead /= max(float(np.linalg.norm(ahead)), 1e-9)
    across = np.array([-ahead[1], ahead[0]])
    a_along, a_across = near @ ahead, near @ across
    b_along, b_across = far @ ahead, far @ across
    wide = float(a_across.max() - a_across.min())
    shared = min(a_across.max(), b_across.max()) - max(a_across.min(), b_across.min())
    b_wide = max(float(b_across.max() - b_across.min()), 1e-3)
    return bool(
        shared >= min_overlap * b_wide
        and b_along.min() >= a_along.min() - slack_m
        and b_along.max() <= a_along.min() + depth_factor * wide + slack_m
    )


def base_hidden(
    pixels: np.ndarray, depth_m: np.ndarray, *, occluder_m: float = 0.03, rows: int = 3
) -> bool:
    """Whether the bottom of a component is hidden from the camera: under most of its
    columns, one of the ``rows`` pixels below its lowest pixel is nearer by ``occluder_m``
    (or the component touches the bottom of the image). Looking under a floating blob one
    sees farther things instead. "Below in the image" is "below in the map" for the upright
    cameras of mobile bases (roll of a few degrees)."""
    return _edge_hidden(pixels, depth_m, +1, occluder_m=occluder_m, rows=rows)


def rests_on_other(
    pixels: np.ndarray,
    flat_points: np.ndarray,
    others: list[np.ndarray],
    *,
    reach_m: float = 0.03,
    slack_m: float = 0.03,
    min_points: int = 10,
    depth_m: np.ndarray | None = None,
) -> bool:
    """Whether a component stands on another one: some other component's points under
    its footprint (its x-y hull grown by ``reach_m``) rise to within ``slack_m`` of its
    lowest points, and no higher. A box on a box, a cup on a tin: the lower object's top
    is a supporting surface too small for a plane (``detect_horizontal_planes``), and the
    upper one hides most of it. The side of a taller neighbour rises above the base, so
    it does not count.

    With the (H, W) ``depth_m``, where the component hides the other one's top in the
    image (``hides_top``: a tin wider than the cup it stands on), what the camera sees of
    the other may end lower, by ``reach_m`` more: seen from above at up to 45 degrees, an
    overhang of ``reach_m`` hides as much height. Not under a panel's edge (thin and long
    across, ``is_panel_part``): boards rest on those."""
    pts = flat_points[pixels]
    pts = pts[finite3(pts)]
    if len(pts) < 3 or not others:
        return False
    z0 = float(np.percentile(pts[:, 2], 2))
    hull = convex_hull(pts[:, :2])
    lo, hi = pts[:, :2].min(axis=0) - reach_m, pts[:, :2].max(axis=0) + reach_m
    for other in others:
        q = flat_points[other]
        box = (q[:, 0] >= lo[0]) & (q[:, 0] <= hi[0]) & (q[:, 1] >= lo[1]) & (q[:, 1] <= hi[1])
        q = q[box]
        if len(q) < min_points:
            continue
        q = q[inside_convex(q[:, :2], hull, margin=-reach_m)]
        if len(q) < min_points:
            continue
        rise = float(np.percentile(q[:, 2], 98)) - z0
        if abs(rise) <= slack_m:
            return True
        if (
            depth_m is not None
            and -(slack_m + reach_m) <= rise < -slack_m
            and hides_top(pixels, other, depth_m)
            and not _is_panel(flat_points[other], depth_m.reshape(-1)[other])
        ):
            return True
    return False


def hides_top(upper: np.ndarray, lower: np.ndarray, depth_m: np.ndarray, *, rows: int = 4) -> bool:
    """Whether component ``upper`` hides the top of ``lower`` (flat pixels of the (H, W)
    ``depth_m``): over half of the columns they share, one of the ``rows`` pixels above
    ``lower``'s highest pixel is ``upper``'s and nearer."""
    h, w = depth_m.shape
    d = depth_m.reshape(-1)
    cols, highest = _column_ends(lower, (h, w), -1)
    shared = np.isin(cols, upper % w)
    cols, highest = cols[shared], highest[shared]
    if not len(cols):
        return False
    mine = np.zeros(h * w, dtype=bool)
    mine[upper] = True
    own = d[highest * w + cols]
    hidden = np.zeros(len(cols), dtype=bool)
    for k in range(1, rows + 1):
        above = highest - k
        idx = np.clip(above, 0, h - 1) * w + cols
        with np.errstate(invalid="ignore"):
            hidden |= (above >= 0) & mine[idx] & (d[idx] < own)
    return bool(hidden.mean() > 0.5)


def _is_panel(points: np.ndarray, depth_m: np.ndarray) -> bool:
    """``is_panel_part`` of a piece's points, thin up to the sensor's noise at its depth."""
    noise = float(np.median(depth_sigma_m(depth_m)))
    return is_panel_part(footprint_sides(points), max_thin_m=0.03 + 4 * noise)


def top_hidden(
    pixels: np.ndarray, depth_m: np.ndarray, *, occluder_m: float = 0.03, rows: int = 4
) -> bool:
    """Whether the top of a component is hidden, as ``base_hidden`` upwards: over most of
    its columns something nearer (a shelf board's front edge, another object) or the top
    of the image is right above its highest pixel, so its height is only a lower bound.
    ``rows`` reaches past the 2 pixels that depth-edge masking takes from the far side."""
    return _edge_hidden(pixels, depth_m, -1, occluder_m=occluder_m, rows=rows)


def unmeasured_around(pixels: np.ndarray, depth_m: np.ndarray, *, radius_px: int = 4) -> float:
    """Fraction of the pixels within ``radius_px`` of a component (flat indices into
    ``depth_m``), outside it, that have no depth reading: near 1 when the component is the
    one patch of a surface the sensor measured (``worker.association.part_of``)."""
    h, w = depth_m.shape
    v, u = np.divmod(np.asarray(pixels), w)
    if len(v) == 0:
        return 0.0
    v0, v1 = max(int(v.min()) - radius_px, 0), min(int(v.max()) + radius_px + 1, h)
    u0, u1 = max(int(u.min()) - radius_px, 0), min(int(u.max()) + radius_px + 1, w)
    inside = np.zeros((v1 - v0, u1 - u0), np.uint8)
    inside[v - v0, u - u0] = 1
    size = 2 * radius_px + 1
    ring = cv2.dilate(inside, np.ones((size, size), np.uint8)).astype(bool) & ~inside.astype(bool)
    if not ring.any():
        return 0.0
    return float(np.isnan(depth_m[v0:v1, u0:u1][ring]).mean())


def _edge_hidden(
    pixels: np.ndarray, depth_m: np.ndarray, step: int, *, occluder_m: float, rows: int
) -> bool:
    """Per column, the component's last pixel going ``step`` (+1 down, -1 up) in the image:
    whether the image ends there or one of the next ``rows`` pixels is nearer by
    ``occluder_m``; true when that holds for half of the columns or more."""
    h, w = depth_m.shape
    cols, vlast = _column_ends(pixels, (h, w), step)
    hidden = (vlast >= h - 1) if step > 0 else (vlast <= 0)
    own = depth_m[vlast, cols]
    for k in range(1, rows + 1):
        nxt = vlast + step * k
        inside = (nxt >= 0) & (nxt < h)
        beyond = depth_m[np.clip(nxt, 0, h - 1), cols]
        with np.errstate(invalid="ignore"):
            hidden |= inside & (beyond < own - occluder_m)
    return bool(hidden.mean() >= 0.5)


def _column_ends(
    pixels: np.ndarray, shape: tuple[int, int], step: int
) -> tuple[np.ndarray, np.ndarray]:
    """The image columns that hold ``pixels`` (flat), ascending, and in each the row of
    their last pixel going ``step`` (+1 down: the lowest, -1 up: the highest)."""
    h, w = shape
    v, u = np.divmod(pixels, w)
    if step > 0:
        edge = np.full(w, -1)
        np.maximum.at(edge, u, v)
        cols = np.flatnonzero(edge >= 0)
    else:
        edge = np.full(w, h)
        np.minimum.at(edge, u, v)
        cols = np.flatnonzero(edge < h)
    return cols, edge[cols]


def reach_from_camera_side(
    xyz: np.ndarray,
    planes: list[PlaneState],
    viewpoint: np.ndarray,
    *,
    reach_m: float = 0.1,
    steps: int = 2,
    margin_m: float = 0.03,
    max_height_m: float = 0.7,
) -> tuple[np.ndarray, np.ndarray]:
    """For points outside every hull: the plane whose hull they reach within ``reach_m``
    moving horizontally away from the camera, and their height above it (-1, NaN if none).

    A plane's hull ends where the frame stops seeing it, so an object at the near edge of
    the view (a mug at the bottom of the image) stands in front of its own plane's hull:
    the table under it is out of view or hidden by the mug. Only the camera side is
    reached: a wall behind a table reaches the table going towards the camera, never away
    from it, so it stays out. On mOSD this finds the two objects that stood at the bottom
    of the image (a tin and a mug)."""
    best = np.full(len(xyz), -1, dtype=np.int64)
    above = np.full(len(xyz), np.nan)
    if not len(xyz) or not planes:
        return best, above
    heights = np.array([p.height for p in planes])
    with np.errstate(invalid="ignore"):
        todo = np.flatnonzero(
            (xyz[:, 2] > heights.min() - TILT_SLACK_M)
            & (xyz[:, 2] <= heights.max() + TILT_SLACK_M + max_height_m)
        )
    near = np.zeros(len(todo), dtype=bool)
    q = xyz[todo]
    bounds = xy_bounds(q)
    for p in planes:  # within reach of the plane's box, above it
        lo, hi = p.hull.min(axis=0) - reach_m, p.hull.max(axis=0) + reach_m
        if bounds is not None and not boxes_meet(lo, hi, *bounds):
            continue
        box = np.flatnonzero(
            (q[:, 0] >= lo[0]) & (q[:, 0] <= hi[0]) & (q[:, 1] >= lo[1]) & (q[:, 1] <= hi[1])
        )
        dz = q[box, 2] - plane_z(p, q[box, :2])
        near[box[(dz > 0) & (dz <= max_height_m)]] = True
    todo = todo[near]
    away = xyz[todo, :2] - np.asarray(viewpoint, dtype=float)[:2]
    away /= np.maximum(np.linalg.norm(away, axis=1, keepdims=True), 1e-9)
    for k in range(1, steps + 1):
        if not len(todo):
            break
        moved = xyz[todo].copy()
        moved[:, :2] += away * (reach_m * k / steps)
        got, got_above = supporting_plane_index(
            moved, planes, margin_m=margin_m, max_height_m=max_height_m
        )
        hit = got >= 0
        best[todo[hit]], above[todo[hit]] = got[hit], got_above[hit]
        todo, away = todo[~hit], away[~hit]
    return best, above


#: Why ``segment_frame`` dropped a piece (``SegmentTrace.verdicts``); None: kept.
REASONS = {
    "min_points": "fewer points than the minimum",
    "too_large": "wider, deeper or taller than the size limit",
    "too_low": "lower than the minimum height above its plane",
    "strip": "a strip (is_strip)",
    "plate": "a vertical plate (is_plate)",
    "thin_from_above": "thin, seen from above near the hull's edge (thin_from_above)",
    "reaches_plane_above": "fills the gap up to a higher plane (reaches_plane_above)",
    "along_edge": "along the edge of its plane's hull (along_edge)",
    "along_seen_edge": "along the edge of the plane as seen in this frame (along_edge)",
    "floating": "its base does not rest on a surface (floating)",
    "panel_part": "a thin part of a piece too large for an object (is_panel_part)",
}


@dataclass
class SegmentTrace:
    """What ``segment_frame`` did at each stage, for explaining a missed object (the
    benchmark's ``--explain``): flat (H * W,) masks and lists of pieces (flat pixels)."""

    plane_of: np.ndarray | None = None  # plane index of each pixel, -1 over none
    height: np.ndarray | None = None  # height above that plane (NaN over none)
    above: np.ndarray | None = None  # above its plane by more than the noise threshold
    masked: np.ndarray | None = None  # removed as a depth edge or a structure
    connected: list[np.ndarray] | None = None  # connected components of the candidates
    split: list[np.ndarray] | None = None  # after the cut at concave creases
    merged: list[np.ndarray] | None = None  # after merge_nested
    verdicts: list[str | None] | None = None  # per merged piece: REASONS key, None kept


@dataclass(frozen=True)
class _Candidates:
    """The pixels above a supporting plane, per pixel over the whole image (flat)."""

    mask: np.ndarray  # bool: above a plane and not masked
    plane_of: np.ndarray  # int: plane index, -1 where none
    height_of: np.ndarray  # float: height above that plane
    threshold: np.ndarray  # per valid pixel: the noise-aware "above" threshold
    marked: np.ndarray  # bool: above a plane, but on a depth edge's mark (not a structure)


def _candidates(
    points: np.ndarray,
    depth_m: np.ndarray,
    planes: list[PlaneState],
    exclude: np.ndarray | None,
    trace: SegmentTrace | None,
    *,
    max_extent_m: float,
    min_above_m: float,
    noise_sigmas: float,
    plane_margin_m: float,
    far_side_edges: bool,
    viewpoint: np.ndarray | None,
    edge_reach_m: float,
) -> _Candidates:
    """Mason 2014 Sec. V: points above a supporting plane and inside its hull, not on a
    depth edge or a structure."""
    h, w, _ = points.shape
    flat = points.reshape(-1, 3)
    idx = np.flatnonzero(finite3(flat))
    plane_idx, above = supporting_plane_index(
        flat[idx], planes, margin_m=plane_margin_m, max_height_m=max_extent_m
    )
    if viewpoint is not None and edge_reach_m > 0:
        out = np.flatnonzero(plane_idx < 0)
        got, got_above = reach_from_camera_side(
            flat[idx[out]], planes, viewpoint, reach_m=edge_reach_m,
            margin_m=plane_margin_m, max_height_m=max_extent_m,
        )  # fmt: skip
        plane_idx[out], above[out] = got, got_above
    threshold = np.maximum(min_above_m, noise_sigmas * depth_sigma_m(depth_m.reshape(-1)[idx]))
    with np.errstate(invalid="ignore"):
        keep = (plane_idx >= 0) & (above > threshold)
    candidate = np.zeros(h * w, dtype=bool)
    candidate[idx[keep]] = True
    plane_of = np.full(h * w, -1, dtype=np.int64)
    plane_of[idx] = plane_idx
    height_of = np.full(h * w, np.nan)
    height_of[idx] = above
    edges = depth_edges(depth_m, far_side_only=far_side_edges).reshape(-1)
    masked = edges if exclude is None else edges | exclude.reshape(-1)
    if trace is not None:
        trace.plane_of, trace.height = plane_of, height_of
        trace.above, trace.masked = candidate.copy(), masked & candidate
    marked = candidate & edges if exclude is None else candidate & edges & ~exclude.reshape(-1)
    return _Candidates(candidate & ~masked, plane_of, height_of, threshold, marked)


def _connected_pieces(candidate: np.ndarray, shape: tuple[int, int], *, connectivity: int,
                      min_pixels: int) -> list[np.ndarray]:  # fmt: skip
    """Connected components of the candidate pixels (flat indices, in pixel order) with at
    least ``min_pixels`` pixels."""
    n, labels = cv2.connectedComponents(
        candidate.reshape(shape).astype(np.uint8), connectivity=connectivity
    )
    flat_labels = labels.reshape(-1)
    order = np.argsort(flat_labels, kind="stable")
    counts = np.bincount(flat_labels, minlength=n)
    starts = np.concatenate([[0], np.cumsum(counts)])
    return [
        order[starts[label] : starts[label + 1]]
        for label in range(1, n)
        if counts[label] >= max(1, min_pixels)
    ]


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
    max_base_fraction: float = 0.35,
    occluder_m: float = 0.03,
    far_side_edges: bool = True,
    furniture_rules: bool = True,
    viewpoint: np.ndarray | None = None,
    edge_reach_m: float = 0.1,
    seen_hulls: list[list[np.ndarray]] | None = None,
    split: Callable[[list[np.ndarray]], list[np.ndarray]] | None = None,
    trace: SegmentTrace | None = None,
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
        noise threshold): objects rest on their supporting surface. A segment whose base is
        higher is still kept when that base is within ``max_base_fraction`` of its height
        (round objects hide their own contact: a ball seen from above) or when something
        nearer hides it (``base_hidden``: a shelf board's front edge, another object)
    far_side_edges : mark only the far side of depth jumps (see ``depth_edges``)
    furniture_rules : drop strips (``is_strip``), vertical plates (``is_plate``),
        components that fill the gap up to a higher plane (``reaches_plane_above``) and
        components along the hull's edge (``along_edge``)
    viewpoint, edge_reach_m : a point outside every hull also belongs to a plane whose
        hull it reaches within ``edge_reach_m`` going away from the camera at ``viewpoint``
        (see ``reach_from_camera_side``)
    seen_hulls : per plane, the hulls of that plane seen in this frame, for the tighter
        edge test (``along_edge`` with 3 cm, 95%, on the view's edges within 10 cm of the
        map hull's edge): in one frame the board and the panel at its end share one pose
        error, so the panel stands right at the board's end
    split : cuts the connected pieces further (``worker.convexity``: at concave creases)
        before vessels are joined to their insides
    trace : filled with every stage's result (``SegmentTrace``)
    """
    if not planes:
        return []
    h, w, _ = points.shape
    flat = points.reshape(-1, 3)
    cand = _candidates(
        points, depth_m, planes, exclude, trace, max_extent_m=max_extent_m,
        min_above_m=min_above_m, noise_sigmas=noise_sigmas, plane_margin_m=plane_margin_m,
        far_side_edges=far_side_edges, viewpoint=viewpoint, edge_reach_m=edge_reach_m,
    )  # fmt: skip
    pieces = _connected_pieces(
        cand.mask, (h, w), connectivity=4 if far_side_edges else 8, min_pixels=min_points // 4
    )
    if trace is not None:
        trace.connected = pieces
    # the hull edges the edge tests count depend on the hull and the camera, not on a piece
    map_edges = [counted_edges(p.hull, viewpoint) for p in planes]
    seen_edges = [
        [(hull, counted_edges(hull, viewpoint, confirm=(p.hull, 0.1))) for hull in seen]
        for p, seen in zip(planes, seen_hulls or [[] for _ in planes], strict=True)
    ]

    def is_furniture(pix: np.ndarray) -> bool:
        if not furniture_rules or len(pix) < min_points:
            return False
        lo, hi = column_bounds(flat[pix])
        reason = _furniture(flat[pix], hi - lo, _plane_of(pix, cand), planes, map_edges,
                            seen_edges, viewpoint)  # fmt: skip
        return reason is not None

    cut = np.zeros(h * w, dtype=bool)  # pixels of the pieces the split divided
    if split is not None:
        pieces = _split_unless_furniture(pieces, split, cut, is_furniture)
    if trace is not None:
        trace.split = pieces
    if far_side_edges:
        pieces = merge_nested(pieces, flat, depth_m.reshape(-1), w, viewpoint=viewpoint)
    segments = []
    verdicts: list[str | None] = []
    base_limit: float | None = None
    for pix in pieces:
        verdict, plane, top = _judge(
            pix, flat, planes, cand, map_edges, seen_edges, min_points=min_points,
            max_extent_m=max_extent_m, min_height_m=min_height_m,
            furniture_rules=furniture_rules, viewpoint=viewpoint,
        )  # fmt: skip
        if verdict is None and furniture_rules and cut[pix].mean() > 0.5:
            if _is_panel(flat[pix], depth_m.reshape(-1)[pix]):
                verdict = "panel_part"
        if verdict is None:
            if base_limit is None:  # one median for the frame, once a piece gets this far
                base_limit = max_base_m + float(np.median(cand.threshold))
            base = float(np.percentile(cand.height_of[pix], 5))
            if (
                base > base_limit
                and base > max_base_fraction * top
                and not base_hidden(pix, depth_m, occluder_m=occluder_m)
                and not rests_on_other(pix, flat, [p for p in pieces if p is not pix],
                                       depth_m=depth_m)
            ):
                verdict = "floating"  # noise, or a surface seen from below
        verdicts.append(verdict)
        if verdict is None:
            segments.append(SegmentMask(np.sort(pix), plane, top))
    if trace is not None:
        trace.merged, trace.verdicts = pieces, verdicts
    if far_side_edges:
        segments = reclaim_marks(segments, cand.marked, depth_m)
    return segments


def reclaim_marks(
    segments: list[SegmentMask], marked: np.ndarray, depth_m: np.ndarray, *,
    steps: int = MARK_DEPTH_PX,
) -> list[SegmentMask]:  # fmt: skip
    """The segments' outlines grown into the far-side marks of the depth edges
    (``depth_edges``): those pixels are the farther surface's, taken out only to part it
    from the nearer one. A ``marked`` pixel (flat) joins the outline of a 4-neighbour's
    segment with no jump between them (``jump_threshold_m``), one pixel a step, ``steps``
    steps (the mark's depth); a pixel two segments reach in one step stays out. The far
    object's visible outline then runs up to its occluder's, as in its image: its box and
    mask are measured on it. Its descriptors keep the segment's own pixels: on an
    occlusion boundary a pixel's colour is the occluder's as much as its own."""
    if not segments or not marked.any():
        return segments
    h, w = depth_m.shape
    owner = np.full((h, w), -1, dtype=np.int64)
    for k, seg in enumerate(segments):
        owner.reshape(-1)[seg.pixels] = k
    depth = np.nan_to_num(depth_m, nan=0.0)
    threshold = jump_threshold_m(depth)
    free = marked.reshape(h, w) & (owner < 0)
    for _ in range(steps):
        claim = np.full((h, w), -1, dtype=np.int64)
        clash = np.zeros((h, w), dtype=bool)
        for dv, du in ((0, 1), (0, -1), (1, 0), (-1, 0)):
            near = _shifted(owner, dv, du, -1)
            step = np.abs(_shifted(depth, dv, du, 0.0) - depth)
            no_jump = step <= np.minimum(_shifted(threshold, dv, du, 0.0), threshold)
            ok = free & (near >= 0) & no_jump
            clash |= ok & (claim >= 0) & (claim != near)
            claim = np.where(ok & (claim < 0), near, claim)
        take = (claim >= 0) & ~clash
        if not take.any():
            break
        owner[take] = claim[take]
        free &= ~take
    flat_owner = owner.reshape(-1)
    grown = flat_owner[marked & (flat_owner >= 0)]
    return [
        replace(seg, outline=np.flatnonzero(flat_owner == k)) if np.any(grown == k) else seg
        for k, seg in enumerate(segments)
    ]  # fmt: skip


def _shifted(image: np.ndarray, dv: int, du: int, fill: float | int) -> np.ndarray:
    """``out[v, u] = image[v + dv, u + du]``, ``fill`` where that is outside."""
    h, w = image.shape
    out = np.full_like(image, fill)
    out[max(0, -dv) : h - max(0, dv), max(0, -du) : w - max(0, du)] = image[
        max(0, dv) : h - max(0, -dv), max(0, du) : w - max(0, -du)
    ]
    return out


def _split_unless_furniture(
    pieces: list[np.ndarray],
    split: Callable[[list[np.ndarray]], list[np.ndarray]],
    cut: np.ndarray,
    is_furniture: Callable[[np.ndarray], bool],
) -> list[np.ndarray]:
    """The pieces cut by ``split``, except those that are furniture as a whole (a shelf's
    panels, whatever their size), which stay whole for the rules to drop: cut at the
    compartment's inside corners, each panel would pass as an object. Marks the pixels
    of the pieces divided in ``cut``."""
    parts = split(pieces)
    parent = np.full(len(cut), -1, dtype=np.int64)
    for k, pix in enumerate(pieces):
        parent[pix] = k
    of: dict[int, list[np.ndarray]] = {}
    for part in parts:
        of.setdefault(int(parent[part[0]]), []).append(part)
    out: list[np.ndarray] = []
    for k, pix in enumerate(pieces):
        subs = of.get(k, [pix])
        if len(subs) > 1 and not is_furniture(pix):
            cut[pix] = True
            out += subs
        else:
            out.append(pix)
    return out


def _judge(
    pix: np.ndarray,
    flat: np.ndarray,
    planes: list[PlaneState],
    cand: _Candidates,
    map_edges: list[np.ndarray],
    seen_edges: list[list[tuple[np.ndarray, np.ndarray]]],
    *,
    min_points: int,
    max_extent_m: float,
    min_height_m: float,
    furniture_rules: bool,
    viewpoint: np.ndarray | None,
) -> tuple[str | None, int, float]:
    """(the REASONS key that drops a piece or None, its plane, its top above the plane)
    by the size and furniture rules."""
    if len(pix) < min_points:
        return "min_points", -1, 0.0
    pts = flat[pix]
    lo, hi = column_bounds(pts)
    extent = hi - lo
    plane = _plane_of(pix, cand)
    top = _top(pts, planes[plane])
    if max(extent[0], extent[1], top) > max_extent_m:
        return "too_large", plane, top
    if top < min_height_m:
        return "too_low", plane, top
    if not furniture_rules:
        return None, plane, top
    reason = _furniture(pts, extent, plane, planes, map_edges, seen_edges, viewpoint)
    return reason, plane, top


def _plane_of(pix: np.ndarray, cand: _Candidates) -> int:
    """The plane most of a piece's pixels stand on."""
    return int(np.bincount(cand.plane_of[pix][cand.plane_of[pix] >= 0]).argmax())


def _top(pts: np.ndarray, plane: PlaneState) -> float:
    return float(np.nanmax(pts[:, 2]) - plane_z(plane, pts[:, :2].mean(axis=0))[0])


def _furniture(
    pts: np.ndarray,
    extent: np.ndarray,
    plane: int,
    planes: list[PlaneState],
    map_edges: list[np.ndarray],
    seen_edges: list[list[tuple[np.ndarray, np.ndarray]]],
    viewpoint: np.ndarray | None,
) -> str | None:
    """The furniture rule a piece meets (a REASONS key), or None."""
    sides = footprint_sides(pts)
    if is_strip(extent):
        return "strip"
    if is_plate(sides, float(extent[2])):
        return "plate"
    if thin_from_above(pts, sides, planes[plane].hull, viewpoint):
        return "thin_from_above"
    if reaches_plane_above(pts, plane, planes):
        return "reaches_plane_above"
    if along_edge(pts, planes[plane].hull, map_edges[plane]):
        return "along_edge"
    if any(
        along_edge(pts, hull, counted, band_m=0.03, min_fraction=0.95)
        for hull, counted in seen_edges[plane]
    ):
        return "along_seen_edge"
    return None
