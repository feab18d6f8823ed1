"""Flat-sided or round (worker/sides.py): hand-computable normal sets, then a rendered
yellow box and yellow cylinder of the office world's size."""

from __future__ import annotations

import numpy as np
import pytest

from models.world import MapSettings
from tests.helpers.scenes import render, table_world
from worker.pipeline import (
    PipelineConfig,
    describe_segment,
    find_segments,
    frame_geometry,
    observe_planes,
    update_plane_state,
)
from worker.sides import (
    FLAT_SIDED_SPLIT,
    MIN_SIDE_POINTS,
    WINDOW_DEG,
    same_side_shape,
    side_flatness,
)

YELLOW = {"kind": "solid", "colors": [[230, 200, 30]]}
CUBE = {"shape": "box", "size": [0.12, 0.12, 0.12], "appearance": YELLOW}
CYLINDER = {"shape": "cylinder", "size": [0.12, 0.12, 0.12], "appearance": YELLOW}


def _sides(azimuth_deg: np.ndarray, plane_height: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Side points 5 cm up an object 10 cm tall, with horizontal normals at these azimuths,
    plus one top point (which sets the top and is not a side)."""
    a = np.radians(azimuth_deg)
    normals = np.column_stack([np.cos(a), np.sin(a), np.zeros_like(a)])
    points = np.column_stack([normals[:, :2] * 0.05, np.full(len(a), plane_height + 0.05)])
    top = np.array([[0.0, 0.0, plane_height + 0.10]])
    return np.vstack([points, top]), np.vstack([normals, [[0.0, 0.0, 1.0]]])


def test_two_perpendicular_walls_are_all_in_one_window():
    """Walls facing 30 and 120 degrees fall on the same direction modulo 90."""
    pts, nrm = _sides(np.repeat([30.0, 120.0], 40))
    assert side_flatness(pts, nrm, 0.0) == pytest.approx(1.0)


def test_directions_spread_evenly_give_the_window_share():
    """Every half degree over a half turn: 4 normals per degree modulo 90, so a window of
    2 * WINDOW_DEG + 1 one-degree bins holds (2 * WINDOW_DEG + 1) / 90 of them."""
    pts, nrm = _sides(np.arange(0.0, 180.0, 0.5) + 0.25, plane_height=0.7)
    assert side_flatness(pts, nrm, 0.7) == pytest.approx((2 * WINDOW_DEG + 1) / 90)


def test_no_measure_without_enough_sides_and_bad_shapes_rejected():
    pts, nrm = _sides(np.full(MIN_SIDE_POINTS - 1, 45.0))
    assert side_flatness(pts, nrm, 0.0) is None
    pts, nrm = _sides(np.full(MIN_SIDE_POINTS, 45.0))
    assert side_flatness(pts, nrm, 0.0) == pytest.approx(1.0)
    # the same points lying within 1 cm of the plane are the base, not sides
    assert side_flatness(pts, nrm, 0.045) is None
    nrm[:, :] = np.nan  # no normals at all
    assert side_flatness(pts, nrm, 0.0) is None
    with pytest.raises(ValueError, match="points and normals"):
        side_flatness(pts, nrm[:, :2], 0.0)


def test_same_side_shape_vetoes_only_flat_against_round():
    s = FLAT_SIDED_SPLIT
    assert same_side_shape(s, s + 0.3) and same_side_shape(s - 0.01, s - 0.2)
    assert not same_side_shape(s, s - 0.01)
    assert same_side_shape(None, 0.1) and same_side_shape(0.9, None)
    assert same_side_shape(0.9, 0.1, None)  # switched off
    assert MapSettings().side_flatness_split == FLAT_SIDED_SPLIT


@pytest.mark.parametrize("eye", [(3.4, 2.8, 1.45), (1.7, 2.9, 1.45), (2.5, 3.4, 1.2)])
def test_a_rendered_cube_is_flat_sided_and_a_cylinder_round(eye):
    """The office world's yellow box and yellow cylinder (12 cm each), turned 25 degrees,
    seen from 1.1-1.6 m with Kinect noise."""
    config = PipelineConfig()
    world = table_world({"cube": CUBE, "cylinder": CYLINDER})
    shot = render(world, {1: (0, 2.3, 1.9, 25.0), 2: (1, 2.75, 2.15, 25.0)}, eye=eye)
    c = shot.camera
    geom = frame_geometry(
        shot.rendered.color,
        shot.rendered.depth_mm,
        1000.0,
        (c.fx, c.fy, c.cx, c.cy),
        shot.pose,
        config,
    )
    ids = iter(range(1, 100))
    planes = update_plane_state([], observe_planes(geom, config), lambda: next(ids), config).planes
    truth = shot.rendered.object_ids.reshape(-1)
    flatness = {}
    for i, m in enumerate(find_segments(geom, planes, config)):
        d = describe_segment(geom, m, planes[m.plane], i, config)
        flatness[int(np.bincount(truth[geom.full_pixels(m.pixels)]).argmax())] = d.flatness
    assert set(flatness) == {1, 2}
    assert flatness[1] is not None and flatness[1] >= FLAT_SIDED_SPLIT + 0.1, flatness
    assert flatness[2] is not None and flatness[2] < FLAT_SIDED_SPLIT - 0.05, flatness
