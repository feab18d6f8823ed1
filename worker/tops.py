"""Objects of one height touching side by side (issue 20: "cans in a touching row"). Their
tops are one level layer that joins them in the image, while their sides meet in valleys:
along a row or a column of the image, the depth there is farther than a few pixels to
either side, as between two convex bodies and never across one face or a convex edge.
LCCP (``worker.convexity``) needs patches on both sides of a valley to see it, and a can
1.5 m off is under five patches tall. Without its valley pixels and its top layer, such a
piece falls apart into the bodies' sides; every pixel of it goes with the side nearest to
it across the floor (an upright object stands under its top), and the cut is kept when at
least half of it runs along a valley (a stray noisy pixel parts nothing).

Departures: no paper (the per-pixel valley is the depth form of LCCP's concave crease,
Stein et al. 2014 Sec. 3.1); the layer is the top of ``worker.stacking.layer_heights``.
Boxes flush side by side have no valley and stay one here (the colour cue may part them);
cans seen end-on, one behind the other, have none the camera sees either."""

from __future__ import annotations

import cv2
import numpy as np
from scipy.spatial import cKDTree

from worker.planes import depth_sigma_m
from worker.stacking import UP_MAX_TILT_DEG, layer_heights

#: pixels a valley is measured over on each side of the cut
VALLEY_REACH_PX = 3
#: the least share of the cut's length that runs along a valley
MIN_VALLEY_SHARE = 0.5


def split_by_tops(
    pieces: list[np.ndarray],
    points: np.ndarray,
    normals: np.ndarray,
    depth_m: np.ndarray,
    *,
    min_part_pixels: int,
    min_layer_pixels: int,
    min_tolerance_m: float = 0.01,
    noise_sigmas: float = 3.0,
) -> list[np.ndarray]:
    """Cut pieces (flat pixel indices of an organized cloud) of objects standing side by
    side, joined by their tops, at the valleys between their sides.

    Parameters
    ----------
    points, normals : (H, W, 3) map-frame points (z up) and unit normals (NaN unknown)
    depth_m : (H, W) camera depth: its noise sets the layer's band and the valley's depth
    min_part_pixels : the least pixels of each part
    min_layer_pixels : the least upward pixels of a layer
    min_tolerance_m, noise_sigmas : the top layer's band, max(min_tolerance_m, noise_sigmas
        * sigma(depth)), as in ``worker.stacking.split_stacked``; a valley is deeper
    """
    if min_part_pixels < 1 or min_layer_pixels < 1:
        raise ValueError("min_part_pixels and min_layer_pixels must be positive")
    h, w, _ = points.shape
    flat_pts = points.reshape(-1, 3)
    flat_nrm = normals.reshape(-1, 3)
    depth = depth_m.reshape(-1)
    up_cos = float(np.cos(np.radians(UP_MAX_TILT_DEG)))
    out: list[np.ndarray] = []
    for pix in pieces:
        if len(pix) < 2 * min_part_pixels:
            out.append(pix)
            continue
        tol = max(min_tolerance_m, noise_sigmas * float(np.median(depth_sigma_m(depth[pix]))))
        parts = _cut(pix, flat_pts[pix], flat_nrm[pix], depth, (h, w), up_cos=up_cos,
                     tol=tol, min_part_pixels=min_part_pixels,
                     min_layer_pixels=min_layer_pixels)  # fmt: skip
        out += parts if parts is not None else [pix]
    return out


def _cut(
    pix: np.ndarray,
    pts: np.ndarray,
    nrm: np.ndarray,
    depth: np.ndarray,
    shape: tuple[int, int],
    *,
    up_cos: float,
    tol: float,
    min_part_pixels: int,
    min_layer_pixels: int,
) -> list[np.ndarray] | None:
    """The piece's parts, one per body its valleys and its top layer part, or None."""
    z = pts[:, 2]
    up = np.isfinite(nrm).all(axis=1) & (np.nan_to_num(nrm[:, 2]) >= up_cos)
    layers = layer_heights(z[up], tol=tol, min_pixels=min_layer_pixels)
    top = up & (np.abs(z - layers[-1]) <= tol) if layers else np.zeros(len(pix), dtype=bool)
    valley = _valleys(pix, depth, shape, tol)
    if not valley.any():
        return None
    cores = _cores(pix, ~(valley | top), shape, min_part_pixels // 2)
    if len(cores) < 2:
        return None
    core_of = np.concatenate([np.full(len(c), k) for k, c in enumerate(cores)])
    tree = cKDTree(pts[np.concatenate(cores), :2])
    _, nearest = tree.query(pts[:, :2])
    group = core_of[nearest]
    counts = np.bincount(group, minlength=len(cores))
    if counts.min() < min_part_pixels:
        return None
    if _valley_share(pix, group, valley, shape) < MIN_VALLEY_SHARE:
        return None
    return [pix[group == k] for k in range(len(cores))]


def _valley_share(pix: np.ndarray, group: np.ndarray, valley: np.ndarray,
                  shape: tuple[int, int]) -> float:  # fmt: skip
    """The share of the 4-neighbour pairs across the cut with a valley pixel in them."""
    h, w = shape
    label = np.full(h * w, -1, dtype=np.int64)
    label[pix] = group
    is_valley = np.zeros(h * w, dtype=bool)
    is_valley[pix] = valley
    img, val = label.reshape(h, w), is_valley.reshape(h, w)
    across = on = 0
    for a, b, va, vb in ((img[:, :-1], img[:, 1:], val[:, :-1], val[:, 1:]),
                         (img[:-1, :], img[1:, :], val[:-1, :], val[1:, :])):  # fmt: skip
        cut = (a >= 0) & (b >= 0) & (a != b)
        across += int(cut.sum())
        on += int((cut & (va | vb)).sum())
    return on / across if across else 0.0


def _valleys(pix: np.ndarray, depth: np.ndarray, shape: tuple[int, int], min_depth_m: float
             ) -> np.ndarray:  # fmt: skip
    """Which of ``pix`` lie in a valley: farther, by more than ``min_depth_m``, than the
    mean of the pixels VALLEY_REACH_PX to either side of it (along a row or a column), both
    in the piece."""
    h, w = shape
    inside = np.zeros(h * w, dtype=bool)
    inside[pix] = True
    rng = np.where(inside.reshape(h, w), depth.reshape(h, w), np.nan)
    k = VALLEY_REACH_PX
    out = np.zeros((h, w), dtype=bool)
    with np.errstate(invalid="ignore"):
        mid = rng[:, k:-k]
        out[:, k:-k] |= mid - 0.5 * (rng[:, : -2 * k] + rng[:, 2 * k :]) > min_depth_m
        mid = rng[k:-k, :]
        out[k:-k, :] |= mid - 0.5 * (rng[: -2 * k, :] + rng[2 * k :, :]) > min_depth_m
    return out.reshape(-1)[pix]


def _cores(pix: np.ndarray, keep: np.ndarray, shape: tuple[int, int], min_pixels: int) -> list:
    """Indices into ``pix`` of the 4-connected parts (in the image) of its ``keep`` pixels
    that hold at least ``min_pixels``."""
    _, w = shape
    v, u = np.divmod(pix, w)
    v0, u0 = int(v.min()), int(u.min())
    img = np.zeros((int(v.max()) - v0 + 3, int(u.max()) - u0 + 3), dtype=np.uint8)
    img[v[keep] - v0 + 1, u[keep] - u0 + 1] = 1
    n, labels = cv2.connectedComponents(img, connectivity=4)
    lab = labels[v - v0 + 1, u - u0 + 1] * keep
    counts = np.bincount(lab, minlength=n)
    return [np.flatnonzero(lab == k) for k in range(1, n) if counts[k] >= min_pixels]
