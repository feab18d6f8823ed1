"""Objects of one height touching side by side (issue 20: "cans in a touching row"). Their
tops are one level layer that joins them in the image, while their sides meet in valleys:
along a row or a column of the image, the depth there is farther than a few pixels to
either side, as between two convex bodies and never across one face or a convex edge.
LCCP (``worker.convexity``) needs patches on both sides of a valley to see it, and a can
1.5 m off is under five patches tall. Without its valley pixels (their gaps down a column
closed) and its top (all of it at the top layer's height or over it), such a piece falls
apart into the bodies' sides; every pixel of it goes with the side nearest to it across
the floor (an upright object stands under its top), and the cut is kept when at least
half of it runs along a valley (a stray noisy pixel parts nothing). Where the sides of two
bodies at a little different depths are already parted by a depth edge's mark below their
tops, down to the feet of both, that gap counts as valley too (a can 1.4 m off, half
behind the next one, shows no valley; the mark is what parts them), unless one side is a
strip in front of the body on both its sides (a mug's handle seen from the front).

Departures: no paper (the per-pixel valley is the depth form of LCCP's concave crease,
Stein et al. 2014 Sec. 3.1); the layer is the top of ``worker.stacking.layer_heights``.
Boxes flush side by side have no valley and stay one here (the colour cue may part them);
cans seen end-on, one behind the other, have none the camera sees either."""

from __future__ import annotations

import cv2
import numpy as np
from scipy.spatial import cKDTree

from worker.segmentation import MARK_DEPTH_PX
from worker.stacking import image_components, layer_band_m, layer_heights, upward

#: pixels a valley is measured over on each side of the cut
VALLEY_REACH_PX = 3
#: the widest gap along a row (pixels not of the piece) that parts two bodies' sides: the
#: depth of a depth edge's mark
GAP_PX = MARK_DEPTH_PX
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
    _, w, _ = points.shape
    flat_pts = points.reshape(-1, 3)
    flat_nrm = normals.reshape(-1, 3)
    depth = depth_m.reshape(-1)
    out: list[np.ndarray] = []
    for pix in pieces:
        if len(pix) < 2 * min_part_pixels:
            out.append(pix)
            continue
        tol = layer_band_m(depth[pix], min_tolerance_m=min_tolerance_m,
                           noise_sigmas=noise_sigmas)  # fmt: skip
        parts = _cut(pix, flat_pts[pix], flat_nrm[pix], depth[pix], w, tol=tol,
                     min_part_pixels=min_part_pixels,
                     min_layer_pixels=min_layer_pixels)  # fmt: skip
        out += parts if parts is not None else [pix]
    return out


def _cut(
    pix: np.ndarray,
    pts: np.ndarray,
    nrm: np.ndarray,
    depth: np.ndarray,
    width: int,
    *,
    tol: float,
    min_part_pixels: int,
    min_layer_pixels: int,
) -> list[np.ndarray] | None:
    """The piece's parts, one per body its valleys and its top layer part, or None."""
    z = pts[:, 2]
    up = upward(nrm)
    layers = layer_heights(z[up], tol=tol, min_pixels=min_layer_pixels)
    # the top is all of the piece at the top layer's height and over it: the lids and the
    # rims and back edges around them (whose normals are not upward) join the bodies too
    top = z >= layers[-1] - tol if layers else np.zeros(len(pix), dtype=bool)
    box = _Box(pix, width)
    valley = _valleys(box, depth, tol)
    if not valley.any():
        return None
    cores = image_components(pix, ~(_closed(box, valley) | top), width, min_part_pixels // 2)
    if len(cores) < 2:
        return None
    core_of = np.concatenate([np.full(len(c), k) for k, c in enumerate(cores)])
    tree = cKDTree(pts[np.concatenate(cores), :2])
    _, nearest = tree.query(pts[:, :2])
    group = core_of[nearest]
    counts = np.bincount(group, minlength=len(cores))
    if counts.min() < min_part_pixels:
        return None
    floor = float(np.percentile(z, 2))  # each group stands on the piece's floor, or not
    feet = np.array([np.percentile(z[group == k], 2) <= floor + tol for k in range(len(cores))])
    if _valley_share(box, group, valley, top, feet, depth, tol) < MIN_VALLEY_SHARE:
        return None
    return [pix[group == k] for k in range(len(cores))]


class _Box:
    """A piece's bounding box in the image: ``image(values)`` lays per-pixel values of the
    piece out on it, ``fill`` elsewhere (the valleys and the cut need only the piece)."""

    def __init__(self, pix: np.ndarray, width: int) -> None:
        v, u = np.divmod(pix, width)
        self.v, self.u = v - v.min(), u - u.min()
        self.shape = (int(self.v.max()) + 1, int(self.u.max()) + 1)

    def image(self, values: np.ndarray, fill: float | int | bool) -> np.ndarray:
        img = np.full(self.shape, fill, dtype=np.asarray(values).dtype)
        img[self.v, self.u] = values
        return img


def _valley_share(
    box: _Box, group: np.ndarray, valley: np.ndarray, top: np.ndarray, feet: np.ndarray,
    depth: np.ndarray, tol: float,
) -> float:  # fmt: skip
    """The share of the 4-neighbour pairs across the cut with a valley pixel in them. Two
    bodies side by side may also be parted along a row by a gap of up to GAP_PX pixels not
    of the piece (a depth edge's mark): a pair of pixels of two groups across such a gap,
    both under the ``top``, counts as a pair across the cut on a valley when both groups
    reach down to the piece's floor (``feet``, per group), the two meet in no lower row,
    and neither side is a strip in front of what lies beyond the gaps on both its sides
    (``_gaps``: a mug's handle, parted by gaps from the body behind it, ends above the
    table, meets the body under them, or stands in front of it)."""
    img, val = box.image(group, -1), box.image(valley, False)
    body = np.where(box.image(top, True), -1, img)  # the bodies' sides, under the top
    across = on = 0
    lowest: dict[tuple[int, int], int] = {}  # per pair of groups, the lowest row they meet
    for a, b, va, vb, dv in ((img[:, :-1], img[:, 1:], val[:, :-1], val[:, 1:], 0),
                             (img[:-1, :], img[1:, :], val[:-1, :], val[1:, :], 1)):  # fmt: skip
        cut = (a >= 0) & (b >= 0) & (a != b)
        across += int(cut.sum())
        on += int((cut & (va | vb)).sum())
        rows, _ = np.nonzero(cut)
        for r, ga, gb in zip(rows.tolist(), a[cut].tolist(), b[cut].tolist(), strict=True):
            key = (min(ga, gb), max(ga, gb))
            lowest[key] = max(lowest.get(key, -1), r + dv)
    for r, left, right in _gaps(img, box.image(depth, np.nan), tol):
        ga, gb = int(body[r, left]), int(body[r, right])
        if ga < 0 or gb < 0 or ga == gb or not (feet[ga] and feet[gb]):
            continue
        if r > lowest.get((min(ga, gb), max(ga, gb)), -1):
            across += 1
            on += 1
    return on / across if across else 0.0


def _gaps(img: np.ndarray, depth: np.ndarray, tol: float) -> list[tuple[int, int, int]]:
    """(row, last column before, first column after) of each gap of 1 to GAP_PX pixels not
    of the piece (``img`` < 0) between two runs of it along a row, but those beside a run
    that has such gaps on both its sides and lies nearer (median camera ``depth``) than
    both runs beyond them by more than ``tol``: a strip in front of one body."""
    out = []
    for r in range(img.shape[0]):
        inside = np.flatnonzero(img[r] >= 0)
        if len(inside) < 2:
            continue
        breaks = np.flatnonzero(np.diff(inside) > 1)
        starts = np.concatenate([[inside[0]], inside[breaks + 1]])
        ends = np.concatenate([inside[breaks], [inside[-1]]])  # inclusive
        near = [float(np.nanmedian(depth[r, a : b + 1])) for a, b in zip(starts, ends, strict=True)]
        small = [starts[k + 1] - ends[k] - 1 <= GAP_PX for k in range(len(starts) - 1)]
        strip = [
            0 < k < len(starts) - 1 and small[k - 1] and small[k]
            and near[k] < min(near[k - 1], near[k + 1]) - tol
            for k in range(len(starts))
        ]  # fmt: skip
        for k in range(len(starts) - 1):
            if small[k] and not (strip[k] or strip[k + 1]):
                out.append((r, int(ends[k]), int(starts[k + 1])))
    return out


def _closed(box: _Box, valley: np.ndarray) -> np.ndarray:
    """The valley pixels with the gaps of up to 2 * VALLEY_REACH_PX pixels along a column
    between them filled: the crease between two upright bodies runs down the image, and
    the sensor's noise leaves holes in it that would join the bodies' sides."""
    img = box.image(valley, False).astype(np.uint8)
    column = np.ones((2 * VALLEY_REACH_PX + 1, 1), np.uint8)
    return cv2.morphologyEx(img, cv2.MORPH_CLOSE, column)[box.v, box.u] > 0


def _valleys(box: _Box, depth: np.ndarray, min_depth_m: float) -> np.ndarray:
    """Which of the piece's pixels (camera ``depth`` each) lie in a valley: farther, by
    more than ``min_depth_m``, than the mean of the pixels VALLEY_REACH_PX to either side
    of it (along a row or a column), both in the piece."""
    rng = box.image(depth, np.nan)
    k = VALLEY_REACH_PX
    out = np.zeros(box.shape, dtype=bool)
    with np.errstate(invalid="ignore"):
        mid = rng[:, k:-k]
        out[:, k:-k] |= mid - 0.5 * (rng[:, : -2 * k] + rng[:, 2 * k :]) > min_depth_m
        mid = rng[k:-k, :]
        out[k:-k, :] |= mid - 0.5 * (rng[: -2 * k, :] + rng[2 * k :, :]) > min_depth_m
    return out[box.v, box.u]
