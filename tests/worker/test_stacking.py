"""Objects standing on other objects (worker.stacking): constructed organized clouds with
known answers, and rendered stacks through the real pipeline."""

from __future__ import annotations

import numpy as np
import pytest

from tests.helpers.scenes import TABLE_HEIGHT, render, segment_objects, table_world
from worker.stacking import layer_heights, split_stacked

UP, FRONT_N = (0.0, 0.0, 1.0), (0.0, -1.0, 0.0)
W = 30


def _cloud(rows: list[tuple[np.ndarray, tuple[float, float, float]]]) -> tuple[np.ndarray, ...]:
    """An organized cloud W pixels wide from rows of (points (W, 3), normal), top row first;
    every pixel is one piece. Returns (points, normals, depth, piece)."""
    points = np.stack([p for p, _ in rows]).astype(np.float64)
    normals = np.stack([np.tile(n, (W, 1)) for _, n in rows]).astype(np.float64)
    depth = np.ones(points.shape[:2])
    return points, normals, depth, np.arange(points.shape[0] * W)


def _row(x: np.ndarray | float, y: np.ndarray | float, z: np.ndarray | float) -> np.ndarray:
    return np.column_stack(np.broadcast_arrays(x, y, z)).astype(np.float64)


XS = np.linspace(0.0, 0.12, W)


def _split(points, normals, depth, piece, **kw):
    opts = {"min_part_pixels": 40, "min_layer_pixels": 20, "min_height_m": 0.02} | kw
    return split_stacked([piece], points, normals, depth, **opts)


def test_a_box_set_back_on_a_lower_box_is_cut_above_the_lower_top():
    # the upper box's top (z 0.20), its front face (y 0.05, z 0.19 .. 0.11), the lower box's
    # visible top (z 0.10, y 0.05 .. 0), the lower box's front face (y 0, z 0.09 .. 0)
    rows = [(_row(XS, 0.05 + 0.01 * k, 0.20), UP) for k in range(4, 0, -1)]
    rows += [(_row(XS, 0.05, z), FRONT_N) for z in np.linspace(0.19, 0.11, 9)]
    rows += [(_row(XS, y, 0.10), UP) for y in np.linspace(0.045, 0.005, 5)]
    rows += [(_row(XS, 0.0, z), FRONT_N) for z in np.linspace(0.09, 0.0, 10)]
    parts = _split(*_cloud(rows))
    # above the layer's band (z > 0.10 + 1 cm): the upper box's top and its face down to 0.12
    upper = [p for p in parts if p.min() == 0]
    assert len(parts) == 2 and set(upper[0].tolist()) == set(range(12 * W))


def test_a_tall_box_beside_a_low_box_is_not_cut_at_the_low_top():
    # the left half: a tall box's front face from z 0.20 down to 0; the right half: a low
    # box's top (z 0.10) and front face; the tall face goes on below the low top
    rows = []
    for z in np.linspace(0.20, 0.0, 21):
        right = 0.10 if z >= 0.10 else z
        pts = _row(XS, 0.0, np.where(XS < 0.06, z, right))
        rows.append((pts, FRONT_N))
    points, normals, depth, piece = _cloud(rows)
    low_top = (points[..., 0] >= 0.06) & (points[..., 2] == 0.10)
    normals[low_top] = UP
    assert len(_split(points, normals, depth, piece)) == 1


def test_a_mugs_walls_around_its_inside_bottom_are_not_cut_from_it():
    # polar layout: the inside bottom (z 0.01, r < 0.03) then the wall (r 0.04) up to 0.10
    angle = np.linspace(0, 2 * np.pi, W, endpoint=False)
    rows = [(_row(r * np.cos(angle), r * np.sin(angle), 0.01), UP) for r in np.linspace(0, 0.03, 8)]
    for z in np.linspace(0.02, 0.10, 12):
        rows.append((_row(0.04 * np.cos(angle), 0.04 * np.sin(angle), z), FRONT_N))
    assert len(_split(*_cloud(rows))) == 1


def test_a_lid_lower_than_a_segment_of_its_own_stays_with_its_jar():
    # a jar's shoulder (z 0.10, y 0 .. 0.04) and a lid on it 1.5 cm tall: under min_height_m
    # above the layer's band
    rows = [(_row(XS, 0.05 + 0.005 * k, 0.115), UP) for k in range(6, 0, -1)]
    rows += [(_row(XS, 0.05, z), FRONT_N) for z in (0.114, 0.112)]
    rows += [(_row(XS, y, 0.10), UP) for y in np.linspace(0.045, 0.005, 5)]
    rows += [(_row(XS, 0.0, z), FRONT_N) for z in np.linspace(0.09, 0.0, 10)]
    cloud = _cloud(rows)
    assert len(_split(*cloud, min_part_pixels=W)) == 1
    assert len(_split(*cloud, min_part_pixels=W, min_height_m=0.004)) == 2


def test_layers_are_runs_of_heights_parted_by_empty_bins():
    z = np.r_[np.full(30, 0.10), np.full(30, 0.101), np.full(40, 0.20), [0.15]]
    assert layer_heights(z, tol=0.01, min_pixels=25) == pytest.approx([0.1005, 0.20], abs=1e-3)
    assert layer_heights(z, tol=0.01, min_pixels=50) == pytest.approx([0.1005], abs=1e-3)
    assert layer_heights(z[:10], tol=0.01, min_pixels=25) == []
    tilted = np.linspace(0.10, 0.14, 200)  # a book leaning on a box: one run, not level
    assert layer_heights(tilted, tol=0.01, min_pixels=25) == []


def test_a_mug_on_a_book_is_cut_though_its_rim_is_no_layer():
    # the mug's wall (r 0.04 around x 0.06, y 0.06) from z 0.04 to 0.13 stands on the
    # book's top (z 0.03), the book's front face below; the only layer is the book's top
    angle = np.linspace(np.pi, 2 * np.pi, W)
    wall = [(_row(0.06 + 0.04 * np.cos(angle), 0.06 + 0.04 * np.sin(angle), z), FRONT_N)
            for z in np.linspace(0.13, 0.045, 10)]  # fmt: skip
    top = [(_row(XS, y, 0.03), UP) for y in np.linspace(0.015, 0.0, 4)]
    face = [(_row(XS, 0.0, z), FRONT_N) for z in np.linspace(0.025, 0.0, 6)]
    parts = _split(*_cloud(wall + top + face))
    assert sorted(len(p) for p in parts) == [10 * W, 10 * W]


def test_bad_sizes_are_refused():
    points, normals, depth, piece = _cloud([(_row(XS, 0.0, 0.1), UP)])
    with pytest.raises(ValueError, match="min_part_pixels"):
        split_stacked([piece], points, normals, depth, min_part_pixels=0, min_layer_pixels=1,
                      min_height_m=0.02)  # fmt: skip


# -- rendered through the pipeline ----------------------------------------------------------
MID_BOX = {"shape": "box", "size": [0.18, 0.13, 0.10],
           "appearance": {"kind": "print", "colors": [[235, 200, 40], [60, 140, 60]]}}
SMALL_BOX = {"shape": "box", "size": [0.11, 0.09, 0.08],
             "appearance": {"kind": "solid", "colors": [[220, 120, 30]]}}
BOOK = {"shape": "book", "size": [0.24, 0.17, 0.03],
        "appearance": {"kind": "two_tone", "colors": [[170, 30, 40], [240, 235, 220]],
                       "split": 0.9}}  # fmt: skip
X, Y = 2.5, 2.0
EYES = {"front": (2.5, 1.0, 1.45), "right": (3.2, 1.2, 1.4), "left": (1.8, 1.2, 1.5)}


def _mains(world, objects, eye) -> list[int]:
    """The object most of each segment is, when it is at least 80 % of it (else 0): the
    foot of an object cut off, within the noise band of the layer it rests on, stays with
    the object below."""
    shot = render(world, objects, eye=eye, target=(X, Y, TABLE_HEIGHT + 0.05))
    out = []
    for held in segment_objects(shot):
        main = max(held, key=held.__getitem__)
        out.append(main if held[main] >= 0.8 * sum(held.values()) else 0)
    return sorted(out)


@pytest.mark.parametrize("eye", sorted(EYES))
def test_a_small_box_turned_on_a_mid_box_is_two_segments(eye):
    """Seen from 1.2 m, the mid box's visible top around the small box is too small to be
    a plane of the map and its creases too short to cut by convexity."""
    world = table_world({"mid": MID_BOX, "small": SMALL_BOX})
    objects = {1: (0, X, Y, 0.0), 2: (1, X - 0.01, Y + 0.01, 30.0, TABLE_HEIGHT + 0.10)}
    assert _mains(world, objects, EYES[eye]) == [1, 2]


@pytest.mark.parametrize("eye", ["right", "left"])
def test_a_mid_box_on_a_book_is_two_segments(eye):
    world = table_world({"book": BOOK, "mid": MID_BOX})
    objects = {1: (0, X, Y, 20.0), 2: (1, X, Y, 0.0, TABLE_HEIGHT + 0.03)}
    assert _mains(world, objects, EYES[eye]) == [1, 2]
