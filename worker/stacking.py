"""Objects standing on other objects (issue 20: "the top of a box is a supporting surface
too (small horizontal planes that are themselves on an object), and an object on it is a
separate segment"). Mason 2014 Sec. V segments what stands above a supporting plane; a box
whose top is too small or too hidden to be one of the map's planes still carries what
stands on it. A piece is cut above a horizontal surface inside it (a level layer of upward
pixels) where a part above the layer rests on it: the part's points lie over none of the
piece's points below the layer (its own body does not go on down, as a box beside a lower
one does), the part does not surround the layer (a mug's walls around its inside bottom),
and it is tall enough to be a segment of its own (a jar's lid is not).

Departures: the layer is found per piece from its pixels' normals, not fitted as a plane
of the map; two objects stacked flush (the upper's face straight above the lower's) have
no visible layer between them and are not cut here (the colour cue may part them)."""

from __future__ import annotations

import cv2
import numpy as np

from worker.planes import depth_sigma_m
from worker.polygons import convex_hull, inside_convex

#: a pixel is part of a horizontal surface when its normal is this close to vertical
UP_MAX_TILT_DEG = 25.0
#: the share of a resting part's points that may lie over the piece below its layer
#: (the cells at the part's foot that touch the lower object's edge)
MAX_OVER_BELOW = 0.3
#: the share of a layer's pixels that may lie inside the part's footprint (its hull)
MAX_LAYER_INSIDE = 0.5


def split_stacked(
    pieces: list[np.ndarray],
    points: np.ndarray,
    normals: np.ndarray,
    depth_m: np.ndarray,
    *,
    min_part_pixels: int,
    min_layer_pixels: int,
    min_height_m: float,
    min_tolerance_m: float = 0.01,
    noise_sigmas: float = 3.0,
    cell_m: float = 0.01,
) -> list[np.ndarray]:
    """Cut pieces (flat pixel indices of an organized cloud) above the horizontal surfaces
    that other objects rest on.

    Parameters
    ----------
    points, normals : (H, W, 3) map-frame points (z up) and unit normals (NaN unknown)
    depth_m : (H, W) camera depth, for the noise of a layer's height
    min_part_pixels : the least pixels of a part cut off, and of what it leaves
    min_height_m : a part cut off is a segment of its own: its top (95th percentile of its
        points' heights) stands this far over the layer's band (a jar's lid does not)
    min_layer_pixels : the least upward pixels of a layer
    min_tolerance_m, noise_sigmas : a layer's points lie within max(min_tolerance_m,
        noise_sigmas * sigma(depth)) of its height; a part rests on it above that
    cell_m : the horizontal grid on which a part's points are over the piece below it
    """
    if min_part_pixels < 1 or min_layer_pixels < 1:
        raise ValueError("min_part_pixels and min_layer_pixels must be positive")
    h, w, _ = points.shape
    flat_pts = points.reshape(-1, 3)
    flat_nrm = normals.reshape(-1, 3)
    depth = depth_m.reshape(-1)

    def cut(pix: np.ndarray) -> list[np.ndarray]:
        """The piece's parts, each cut again (a stack of three), in the piece's place."""
        if len(pix) < 2 * min_part_pixels:
            return [pix]
        tol = layer_band_m(depth[pix], min_tolerance_m=min_tolerance_m,
                           noise_sigmas=noise_sigmas)  # fmt: skip
        parts = _cut_once(pix, flat_pts[pix], flat_nrm[pix], w, tol=tol,
                          min_part_pixels=min_part_pixels, min_layer_pixels=min_layer_pixels,
                          min_height_m=min_height_m, cell_m=cell_m)  # fmt: skip
        return [pix] if parts is None else [q for part in parts for q in cut(part)]

    return [part for pix in pieces for part in cut(pix)]


def layer_band_m(depth_m: np.ndarray, *, min_tolerance_m: float, noise_sigmas: float) -> float:
    """How far a layer's points lie from its height, for a piece at these depths:
    max(min_tolerance_m, noise_sigmas * the median sigma of the sensor's noise)."""
    return max(min_tolerance_m, noise_sigmas * float(np.median(depth_sigma_m(depth_m))))


def upward(normals: np.ndarray) -> np.ndarray:
    """Which of (N, 3) unit normals (NaN unknown) are within UP_MAX_TILT_DEG of vertical."""
    up_cos = float(np.cos(np.radians(UP_MAX_TILT_DEG)))
    return np.isfinite(normals).all(axis=1) & (np.nan_to_num(normals[:, 2]) >= up_cos)


def image_components(
    pix: np.ndarray, mask: np.ndarray, width: int, min_pixels: int
) -> list[np.ndarray]:
    """Indices into ``pix`` (flat pixels of an image ``width`` wide) of the 4-connected
    parts (in the image) of ``pix[mask]`` with at least ``min_pixels`` pixels."""
    v, u = np.divmod(pix, width)
    v0, u0 = int(v.min()), int(u.min())
    img = np.zeros((int(v.max()) - v0 + 1, int(u.max()) - u0 + 1), dtype=np.uint8)
    img[v[mask] - v0, u[mask] - u0] = 1
    n, labels = cv2.connectedComponents(img, connectivity=4)
    lab = np.where(mask, labels[v - v0, u - u0], 0)
    counts = np.bincount(lab, minlength=n)
    return [np.flatnonzero(lab == k) for k in range(1, n) if counts[k] >= min_pixels]


def layer_heights(z: np.ndarray, *, tol: float, min_pixels: int) -> list[float]:
    """Heights of the level layers among upward pixels at heights ``z``: runs of histogram
    bins (tol / 2 wide) holding pixels, parted by empty bins, of at least ``min_pixels``
    pixels, of which 80 % lie within ``tol`` of the run's median height (a tilted surface,
    a book leaning on a box, spans more and is no layer); their medians, lowest first."""
    if len(z) < min_pixels:
        return []
    bins = np.floor((z - z.min()) / (tol / 2.0)).astype(np.int64)
    counts = np.bincount(bins)
    sparse = counts < max(2, min_pixels // 10)  # a few stray normals do not join two layers
    run = np.cumsum(sparse)  # one id per run of occupied bins
    heights = []
    for r in np.unique(run[~sparse]):
        members = z[np.isin(bins, np.flatnonzero((run == r) & ~sparse))]
        if len(members) < min_pixels:
            continue
        mid = float(np.median(members))
        lo, hi = np.percentile(members, [10, 90])
        if lo >= mid - tol and hi <= mid + tol:
            heights.append(mid)
    return sorted(heights)


def _cut_once(
    pix: np.ndarray,
    pts: np.ndarray,
    nrm: np.ndarray,
    width: int,
    *,
    tol: float,
    min_part_pixels: int,
    min_layer_pixels: int,
    min_height_m: float,
    cell_m: float,
) -> list[np.ndarray] | None:
    """The piece cut above its lowest layer that a part rests on: [lower, part, ...], or
    None when no layer carries one."""
    z = pts[:, 2]
    up = upward(nrm)
    layers = layer_heights(z[up], tol=tol, min_pixels=min_layer_pixels)
    for height in layers:  # the top layer too: a mug's rim or a can's curve is no layer
        above = z > height + tol
        if above.sum() < min_part_pixels or (~above).sum() < min_part_pixels:
            continue
        layer = up & (np.abs(z - height) <= tol)
        below = z < height - tol
        resting = [
            part
            for part in image_components(pix, above, width, min_part_pixels)
            if np.percentile(z[part], 95) >= height + tol + min_height_m
            and _rests_on(pts[part], pts[below], pts[layer], cell_m)
        ]
        if not resting:
            continue
        taken = np.zeros(len(pix), dtype=bool)
        for part in resting:
            taken[part] = True
        if (~taken).sum() < min_part_pixels:
            continue
        return [pix[~taken]] + [pix[part] for part in resting]
    return None


def _rests_on(part: np.ndarray, below: np.ndarray, layer: np.ndarray, cell_m: float) -> bool:
    """A part (points above a layer) rests on the layer: few of its points lie over the
    piece's points below the layer, on a ``cell_m`` grid, and most of the layer lies
    outside the part's footprint (its convex hull)."""
    if len(below):
        over = np.isin(_cell_keys(part, cell_m), _cell_keys(below, cell_m))
        if over.mean() > MAX_OVER_BELOW:
            return False
    if not len(layer):
        return False
    inside = inside_convex(layer[:, :2], convex_hull(part[:, :2]))
    return bool(inside.mean() <= MAX_LAYER_INSIDE)


def _cell_keys(pts: np.ndarray, cell_m: float) -> np.ndarray:
    cells = np.floor(pts[:, :2] / cell_m).astype(np.int64)
    return cells[:, 0] * (1 << 32) + cells[:, 1]
