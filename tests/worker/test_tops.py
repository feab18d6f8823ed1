"""Objects of one height touching side by side (worker.tops): constructed organized clouds
with known answers, and a rendered row of cans through the real pipeline."""

from __future__ import annotations

import numpy as np
import pytest

from tests.helpers.scenes import TABLE_HEIGHT, render, segment_objects, table_world
from worker.tops import split_by_tops

PX = 0.005  # metres a pixel, across and up
R = 0.033  # a can's radius
CAMERA_Y = -1.0  # the camera looks along +y from here


def _front(radii_and_centres: list[tuple[float, float]], width_m: float, height_m: float,
           lid_rows: int = 4) -> tuple[np.ndarray, ...]:  # fmt: skip
    """An organized cloud of upright cylinders (radius, centre x) standing in a row on
    y = radius, seen from the front: ``lid_rows`` rows of their level tops (z = height_m),
    then their sides down to z = 0. Returns (points, normals, depth, piece)."""
    xs = np.arange(0.0, width_m, PX)
    front = np.full(len(xs), np.nan)
    nx = np.zeros(len(xs))
    for r, cx in radii_and_centres:
        inside = np.abs(xs - cx) < r
        y = r - np.sqrt(np.maximum(r * r - (xs - cx) ** 2, 0.0))
        take = inside & ~(front <= y)
        front[take], nx[take] = y[take], ((xs - cx) / r)[take]
    keep = np.isfinite(front)
    xs, front, nx = xs[keep], front[keep], nx[keep]
    ny = -np.sqrt(np.maximum(1.0 - nx**2, 0.0))
    rows, normals = [], []
    for k in range(lid_rows):  # the tops, receding from the front edge to the centre line
        y = front + (R - front) * (lid_rows - k) / lid_rows
        rows.append(np.column_stack([xs, y, np.full(len(xs), height_m)]))
        normals.append(np.tile([0.0, 0.0, 1.0], (len(xs), 1)))
    for z in np.arange(height_m - PX, 0.0, -PX):
        rows.append(np.column_stack([xs, front, np.full(len(xs), z)]))
        normals.append(np.column_stack([nx, ny, np.zeros(len(xs))]))
    points, nrm = np.stack(rows), np.stack(normals)
    depth = points[..., 1] - CAMERA_Y
    return points, nrm, depth, np.arange(points.shape[0] * points.shape[1])


def _split(points, normals, depth, piece):
    return split_by_tops([piece], points, normals, depth, min_part_pixels=40,
                         min_layer_pixels=20)  # fmt: skip


def _x_ranges(points, parts) -> list[tuple[float, float]]:
    x = points[..., 0].reshape(-1)
    return sorted((float(x[p].min()), float(x[p].max())) for p in parts)


def test_three_cans_touching_in_a_row_are_cut_along_their_valleys():
    cloud = _front([(R, R), (R, 3 * R), (R, 5 * R)], 6 * R, 0.12)
    parts = _split(*cloud)
    assert len(parts) == 3
    for (lo, hi), k in zip(_x_ranges(cloud[0], parts), range(3), strict=True):
        assert lo >= 2 * k * R - PX and hi <= 2 * (k + 1) * R + PX  # one can each


def test_a_rim_at_the_tops_height_does_not_join_the_cans():
    # the back edges of the lids: a row at the lids' height whose normals are not upward,
    # joined across the seams; the top is all of the piece at that height
    points, normals, depth, piece = _front([(R, R), (R, 3 * R), (R, 5 * R)], 6 * R, 0.12)
    normals[0] = [0.0, 1.0, 0.0]
    points[0, :, 2] = 0.12 + 0.002
    parts = _split(points, normals, depth, piece)
    assert len(parts) == 3


def test_a_hole_in_a_valley_does_not_join_the_cans():
    # the noise leaves four rows of the seams without their valley: the depth there is the
    # mean of the pixels three to either side, as over a face
    points, normals, depth, piece = _front([(R, R), (R, 3 * R), (R, 5 * R)], 6 * R, 0.12)
    x = points[0, :, 0]
    for seam in (2 * R, 4 * R):
        u = int(np.argmin(np.abs(x - seam)))
        for c in range(u - 2, u + 3):
            depth[10:14, c] = 0.5 * (depth[10:14, c - 3] + depth[10:14, c + 3])
    parts = _split(points, normals, depth, piece)
    assert len(parts) == 3
    for (lo, hi), k in zip(_x_ranges(points, parts), range(3), strict=True):
        assert lo >= 2 * k * R - PX and hi <= 2 * (k + 1) * R + PX


def _two_cans_parted_by_an_edge_mark(gap_rows: slice) -> tuple[np.ndarray, ...]:
    """Two cans side by side whose seam shows a valley only in the three rows under the
    lids (the rest smoothed as over a face), with the two columns at the seam left out of
    the piece in ``gap_rows`` (a depth edge's mark: one can a little behind the other)."""
    points, normals, depth, piece = _front([(R, R), (R, 3 * R)], 4 * R, 0.12)
    u = int(np.argmin(np.abs(points[0, :, 0] - 2 * R)))
    for c in range(u - 2, u + 3):
        depth[7:, c] = 0.5 * (depth[7:, c - 3] + depth[7:, c + 3])
    keep = np.ones(depth.shape, dtype=bool)
    keep[gap_rows, u - 1 : u + 1] = False
    return points, normals, depth, piece[keep.reshape(-1)]


def test_cans_parted_by_a_depth_edge_down_to_their_feet_are_cut():
    points, normals, depth, piece = _two_cans_parted_by_an_edge_mark(slice(4, None))
    parts = _split(points, normals, depth, piece)
    assert len(parts) == 2
    x, z = points[..., 0].reshape(-1), points[..., 2].reshape(-1)
    sides = [p[z[p] < 0.1] for p in parts]  # under the lids, each part is one can's side
    assert sorted((x[s] > 2 * R).all() or (x[s] < 2 * R).all() for s in sides) == [True, True]
    assert (x[sides[0]] < 2 * R).all() != (x[sides[1]] < 2 * R).all()


def test_without_the_edge_mark_the_smoothed_seam_stays_whole():
    # the control: the same cans, their seam smoothed and no gap, have too little valley
    points, normals, depth, piece = _two_cans_parted_by_an_edge_mark(slice(0, 0))
    assert len(_split(points, normals, depth, piece)) == 1


def test_a_gap_that_ends_above_the_feet_parts_nothing():
    # a mug's handle: the gaps beside it end and the body goes on under them
    points, normals, depth, piece = _two_cans_parted_by_an_edge_mark(slice(4, 20))
    assert len(_split(points, normals, depth, piece)) == 1


def test_a_gap_beside_a_part_that_does_not_reach_the_floor_parts_nothing():
    # the right-hand body ends 2 cm over the table (a handle's lower end): no feet
    points, normals, depth, piece = _two_cans_parted_by_an_edge_mark(slice(4, None))
    v, u = np.divmod(piece, depth.shape[1])
    short = (points[v, u, 0] > 2 * R) & (points[v, u, 2] < 0.02)
    assert len(_split(points, normals, depth, piece[~short])) == 1


@pytest.mark.parametrize(("offset_m", "parts"), [(-0.03, 1), (0.03, 3)])
def test_a_strip_in_front_of_one_body_between_gaps_parts_nothing(offset_m, parts):
    """A mug's handle seen from the front: a strip 3 cm nearer than the body on both its
    sides, parted from it by edge marks, is no body of its own; the same strip 3 cm behind
    them (a third can, half hidden by two) is cut off as the cans are."""
    points, normals, depth, piece = _two_cans_parted_by_an_edge_mark(slice(4, None))
    points, normals, depth = points.copy(), normals.copy(), depth.copy()
    u = int(np.argmin(np.abs(points[0, :, 0] - 2 * R)))
    strip = slice(u + 1, u + 5)
    depth[4:, strip] += offset_m
    points[4:, strip, 1] += offset_m
    keep = np.ones(depth.shape, dtype=bool)
    keep[4:, u + 5 : u + 7] = False
    flat = keep.reshape(-1)[piece]
    assert len(_split(points, normals, depth, piece[flat])) == parts


def test_one_wide_round_body_has_no_valley_and_is_not_cut():
    cloud = _front([(0.1, 0.1)], 0.2, 0.12)
    assert len(_split(*cloud)) == 1


def test_a_flat_face_with_its_top_is_not_cut():
    # a box's front (y 0) and its top; its top rows are one level layer as the cans' are
    cloud = _front([(10.0, 0.1)], 0.2, 0.12)  # a cylinder so wide its front is flat
    assert len(_split(*cloud)) == 1


def test_bad_sizes_are_refused():
    points, normals, depth, piece = _front([(R, R)], 2 * R, 0.12)
    with pytest.raises(ValueError, match="min_part_pixels"):
        split_by_tops([piece], points, normals, depth, min_part_pixels=0, min_layer_pixels=1)


CAN = {"shape": "cylinder", "size": [0.066, 0.066, 0.12],
       "appearance": {"kind": "label", "colors": [[200, 200, 205], [190, 30, 35]],
                      "band": [0.15, 0.85]}}  # fmt: skip
X, Y = 2.5, 2.0


@pytest.mark.parametrize("side_m", [0.0, 0.5])
def test_three_cans_in_a_row_seen_from_1_6_m_are_three_segments(side_m):
    """From 1.6 m the row is under five patches tall and the convexity cut keeps it whole."""
    world = table_world({"a": CAN, "b": CAN, "c": CAN})
    objects = {1: (0, X - 0.066, Y, 0.0), 2: (1, X, Y, 0.0), 3: (2, X + 0.066, Y, 0.0)}
    shot = render(world, objects, eye=(X + side_m, Y - 1.6, 1.45),
                  target=(X, Y, TABLE_HEIGHT + 0.05))  # fmt: skip
    mains = []
    for held in segment_objects(shot):
        main = max(held, key=held.__getitem__)
        assert held[main] >= 0.85 * sum(held.values())
        mains.append(main)
    assert sorted(mains) == [1, 2, 3]
