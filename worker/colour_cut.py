"""Colour as a second cue where the geometry cannot tell (issue 20: "colour edges are a
second cue where geometry alone cannot tell (two boxes flush side by side)"): flush boxes
have coplanar faces and no crease between them, so ``worker.convexity`` keeps them one
piece. A piece whose two sides of a vertical plane hold palettes that hardly overlap is
cut there. Vertical, because objects on a table stand side by side: a horizontal split
would cut a can's lid from its label or a bottle's cap from its body. Only nearly
disjoint palettes: one real object often has two colours, but they share some (a print's
white, a shadow's black); looser thresholds cut real objects (docs/benchmarks.md)."""

from __future__ import annotations

import numpy as np

#: hue bins for coloured pixels; grey pixels (low saturation) fall into GREY_BINS by value
HUE_BINS = 12
GREY_BINS = 3
#: saturation (0-1) below which a pixel is grey: white, black or grey print, a metal lid
GREY_SATURATION = 0.25
#: split positions tried along each axis, as quantiles of the piece's points
POSITIONS = np.linspace(0.2, 0.8, 13)
#: the largest share of colour the two sides of a cut may have in common
MAX_OVERLAP = 0.05
#: pixels of a piece the split is searched on (its histograms are shares, so a sample holds)
SAMPLE = 1500


def colour_bins(rgb: np.ndarray) -> np.ndarray:
    """Per-pixel bin of (N, 3) uint8 colours: the hue (HUE_BINS) of saturated pixels, the
    value (GREY_BINS) of the others. Hue does not change with the shading of a face, so
    the lit top and the shaded side of one object share their bins."""
    c = np.asarray(rgb, dtype=np.float64) / 255.0
    top, low = c.max(axis=1), c.min(axis=1)
    span = top - low
    sat = np.where(top > 0, span / np.maximum(top, 1e-9), 0.0)
    r, g, b = c[:, 0], c[:, 1], c[:, 2]
    safe = np.maximum(span, 1e-9)
    hue = np.where(top == r, ((g - b) / safe) % 6.0,
                   np.where(top == g, (b - r) / safe + 2.0, (r - g) / safe + 4.0))  # fmt: skip
    hue_bin = np.minimum((hue / 6.0 * HUE_BINS).astype(np.int64), HUE_BINS - 1)
    grey_bin = HUE_BINS + np.minimum((top * GREY_BINS).astype(np.int64), GREY_BINS - 1)
    return np.where(sat >= GREY_SATURATION, hue_bin, grey_bin)


def best_vertical_split(
    xy: np.ndarray, rgb: np.ndarray, *, min_pixels: int, sample: int = SAMPLE
) -> tuple[float, np.ndarray] | None:
    """The vertical plane through a piece (points' horizontal coordinates ``xy``, colours
    ``rgb`` binned by ``colour_bins``) whose two sides' colour histograms overlap least
    (histogram intersection, Swain & Ballard 1991), over the piece's two horizontal
    principal axes and POSITIONS along each, searched on at most ``sample`` of its pixels
    (evenly spaced); sides of fewer than ``min_pixels`` are not tried. Returns (overlap,
    boolean mask of one side over all the pixels), or None when no split leaves both
    sides large enough."""
    n = len(xy)
    if n < 2 * min_pixels:
        return None
    centred = xy - xy.mean(axis=0)
    _, axes = np.linalg.eigh(centred.T @ centred)
    pick = np.linspace(0, n - 1, min(n, sample)).astype(np.int64)
    m = len(pick)
    onehot = np.zeros((m, HUE_BINS + GREY_BINS))
    onehot[np.arange(m), colour_bins(rgb[pick])] = 1.0
    best: tuple[float, np.ndarray, float] | None = None
    for axis in axes.T:
        t = centred[pick] @ axis
        order = np.argsort(t, kind="stable")
        below = np.cumsum(onehot[order], axis=0)  # histogram of the first k+1 samples
        for q in POSITIONS:
            k = int(q * m)
            if k < 1 or k >= m or q * n < min_pixels or (1 - q) * n < min_pixels:
                continue
            left = below[k - 1] / k
            right = (below[-1] - below[k - 1]) / (m - k)
            overlap = float(np.minimum(left, right).sum())
            if best is None or overlap < best[0]:
                best = (overlap, axis, float(t[order[k - 1]]))
    if best is None:
        return None
    overlap, axis, at = best
    return overlap, centred @ axis <= at


def split_by_colour(
    pieces: list[np.ndarray],
    points: np.ndarray,
    color: np.ndarray,
    *,
    min_part_pixels: int,
    max_overlap: float = MAX_OVERLAP,
    depth: int = 2,
) -> list[np.ndarray]:
    """Cut each piece (flat pixel indices into (H, W, 3) map-frame ``points`` and RGB
    ``color``) along the vertical plane of ``best_vertical_split`` when its sides' colours
    overlap by less than ``max_overlap``, and the sides again, ``depth`` times."""
    xyz = points.reshape(-1, 3)
    rgb = color.reshape(-1, 3)
    out: list[np.ndarray] = []
    todo = [(p, depth) for p in pieces]
    while todo:
        p, left = todo.pop(0)
        found = None
        if left > 0:
            found = best_vertical_split(xyz[p, :2], rgb[p], min_pixels=min_part_pixels)
        if found is None or found[0] >= max_overlap:
            out.append(p)
            continue
        side = found[1]
        todo += [(np.sort(p[side]), left - 1), (np.sort(p[~side]), left - 1)]
    return out
