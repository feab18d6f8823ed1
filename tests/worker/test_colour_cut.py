"""The colour cue (``worker.colour_cut``): hue bins that ignore shading, the vertical split
whose sides share least colour, and the cut that only parts nearly disjoint palettes."""

from __future__ import annotations

import numpy as np

from worker.colour_cut import GREY_BINS, HUE_BINS, best_vertical_split, colour_bins, split_by_colour

RED, DARK_RED, BLUE = (200, 40, 40), (100, 20, 20), (50, 80, 190)
WHITE, GREY = (245, 245, 245), (60, 60, 60)


def test_a_colour_and_its_shade_share_a_bin_and_greys_go_by_value():
    bins = colour_bins(np.array([RED, DARK_RED, BLUE, WHITE, GREY], dtype=np.uint8))
    assert bins[0] == bins[1] == 0  # red, lit or shaded: hue 0
    assert bins[2] == int(227 / 360 * HUE_BINS)  # this blue's hue: 227 degrees
    assert bins[3] == HUE_BINS + GREY_BINS - 1 and bins[4] == HUE_BINS
    assert set(bins.tolist()) <= set(range(HUE_BINS + GREY_BINS))


def _flush(left_colours, right_colours, n=200):
    """Points in two 10 cm halves side by side along x (a 2-D grid), coloured per half by
    cycling through the given colours; returns (points (1, 2n, 3), colours (1, 2n, 3))."""
    u = np.arange(n)
    x = np.r_[0.1 * (u % 20) / 20, 0.1 + 0.1 * (u % 20) / 20]
    y = np.r_[0.05 * (u // 20) / 10, 0.05 * (u // 20) / 10]
    points = np.column_stack([x, y, np.full(2 * n, 0.8)])[None]
    cols = [left_colours[k % len(left_colours)] for k in range(n)]
    cols += [right_colours[k % len(right_colours)] for k in range(n)]
    return points, np.array(cols, dtype=np.uint8)[None]


def test_two_flush_boxes_of_disjoint_palettes_are_cut_at_their_seam():
    points, colours = _flush([RED, WHITE], [BLUE])  # a red-white print beside a blue box
    found = best_vertical_split(points[0, :, :2], colours[0], min_pixels=50)
    assert found is not None and found[0] == 0.0
    one_side = np.flatnonzero(found[1]).tolist()
    assert one_side in (list(range(200)), list(range(200, 400)))  # cut at the seam
    parts = split_by_colour([np.arange(400)], points, colours, min_part_pixels=50)
    assert sorted(p.tolist() for p in parts) == [list(range(200)), list(range(200, 400))]


def test_shared_colour_or_small_sides_keep_a_piece_whole():
    # one print box: both halves hold the same palette
    points, colours = _flush([RED, WHITE], [WHITE, RED])
    parts = split_by_colour([np.arange(400)], points, colours, min_part_pixels=50)
    assert len(parts) == 1
    # two palettes sharing a tenth of their colour (a white margin on the blue box)
    points, colours = _flush([RED, WHITE], [BLUE] * 9 + [WHITE])
    assert len(split_by_colour([np.arange(400)], points, colours, min_part_pixels=50)) == 1
    # too small to leave two parts of the asked size
    points, colours = _flush([RED], [BLUE])
    assert len(split_by_colour([np.arange(400)], points, colours, min_part_pixels=201)) == 1
