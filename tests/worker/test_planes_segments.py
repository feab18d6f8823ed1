"""Planes and segments on constructed scenes: a box on a table is one segment with the
right dimensions; the table is one plane at its height; the floor is recognised."""

from __future__ import annotations

import numpy as np
import pytest

from tests.helpers.scenes import BOX, TABLE, TABLE_HEIGHT, render, table_world
from worker.geometry import pose_matrix
from worker.pipeline import (
    PipelineConfig,
    describe_segment,
    find_segments,
    frame_geometry,
    observe_planes,
    update_plane_state,
)
from worker.planes import PlaneObservation, PlaneState, matching_planes, merge_observation
from worker.polygons import convex_hull

CONFIG = PipelineConfig()


def _geometry(shot):
    c = shot.camera
    return frame_geometry(
        shot.rendered.color,
        shot.rendered.depth_mm,
        1000.0,
        (c.fx, c.fy, c.cx, c.cy),
        shot.pose,
        CONFIG,
    )


def _planes(geom):
    ids = iter(range(1, 100))
    return update_plane_state([], observe_planes(geom, CONFIG), lambda: next(ids), CONFIG).planes


@pytest.fixture(scope="module")
def box_scene():
    world = table_world({"box": BOX})
    # a corner view from 1 m above and beside the table: top and two faces visible
    shot = render(world, {1: (0, 2.5, 2.0, 30.0)}, eye=(3.3, 2.9, 1.55), target=(2.5, 2.0, 0.85))
    geom = _geometry(shot)
    return shot, geom, _planes(geom)


def test_table_is_one_plane_at_its_height_and_the_floor_is_flagged(box_scene):
    _, _, planes = box_scene
    table = [p for p in planes if not p.is_floor]
    assert len(table) == 1
    assert table[0].height == pytest.approx(TABLE_HEIGHT, abs=0.01)
    assert np.degrees(np.arccos(table[0].normal[2])) < 2.0
    lo, hi = table[0].hull.min(axis=0), table[0].hull.max(axis=0)
    assert lo[0] >= TABLE["x"] - TABLE["width"] / 2 - 0.05
    assert hi[0] <= TABLE["x"] + TABLE["width"] / 2 + 0.05
    assert all(abs(p.height) < 0.02 for p in planes if p.is_floor)


def test_box_on_table_is_one_segment_with_its_dimensions(box_scene):
    shot, geom, planes = box_scene
    masks = find_segments(geom, planes, CONFIG)
    assert len(masks) == 1
    d = describe_segment(geom, masks[0], planes[masks[0].plane], 0, CONFIG)
    assert d.dims.height == pytest.approx(0.30, abs=0.01)
    assert d.dims.width == pytest.approx(0.20, abs=0.01)
    assert d.dims.depth == pytest.approx(0.10, abs=0.01)
    # the footprint rectangle is centred on the box (the centroid of the visible surface
    # points leans towards the camera)
    assert (d.dims.center_x, d.dims.center_y) == pytest.approx((2.5, 2.0), abs=0.01)
    # the mask is the box: nearly all of its pixels are the box in the ground truth
    ids = shot.rendered.object_ids.reshape(-1)
    assert (ids[geom.full_pixels(masks[0].pixels)] == 1).mean() > 0.9
    assert d.vfh.shape == (308,) and d.color_hist.sum() == pytest.approx(1.0)
    assert len(d.voxels) > 100 and d.pixel_count == len(geom.full_pixels(masks[0].pixels))


def test_empty_table_has_no_segments():
    world = table_world({"box": BOX})
    shot = render(world, {}, eye=(3.3, 2.9, 1.55))
    geom = _geometry(shot)
    assert find_segments(geom, _planes(geom), CONFIG) == []


def test_object_larger_than_the_limit_is_dropped():
    big = {**BOX, "size": [0.9, 0.3, 0.3]}  # 0.9 m > max_extent_m 0.7 (Mason 2012)
    world = table_world({"big": big})
    shot = render(world, {1: (0, 2.5, 2.0, 0.0)}, eye=(3.3, 2.9, 1.55))
    geom = _geometry(shot)
    assert find_segments(geom, _planes(geom), CONFIG) == []


def _obs(height, x0, x1):
    hull = convex_hull(np.array([[x0, 0.0], [x1, 0.0], [x1, 1.0], [x0, 1.0]]))
    return PlaneObservation(height, np.array([0, 0, 1.0]), hull, 1.0, 1000, np.arange(3))


def test_plane_state_merges_same_height_overlapping_hulls():
    first = PlaneState(1, 0.75, np.array([0, 0, 1.0]), _obs(0.75, 0, 1).hull, 1.0, 1000)
    same = _obs(0.76, 0.5, 2.0)
    other_height = _obs(0.85, 0.5, 2.0)
    apart = _obs(0.75, 3.0, 4.0)
    assert [p.id for p in matching_planes(same, [first])] == [1]
    assert matching_planes(other_height, [first]) == []
    assert matching_planes(apart, [first]) == []
    grown = merge_observation(first, same)
    assert grown.area == pytest.approx(2.0, abs=1e-6) and grown.height == pytest.approx(0.755)
    ids = iter([7, 8])
    update = update_plane_state([first], [same, apart], lambda: next(ids), CONFIG)
    assert [p.id for p in update.planes] == [1, 7] and update.observed == [1, 7]


def test_pose_error_moves_points_not_segments(box_scene):
    """A frame posted with a wrong pose still yields the box (planes follow the pose)."""
    shot, _, _ = box_scene
    wrong = pose_matrix((0.03, -0.02, 0.0), (0, 0, 0, 1)) @ shot.pose
    c = shot.camera
    geom = frame_geometry(
        shot.rendered.color, shot.rendered.depth_mm, 1000.0, (c.fx, c.fy, c.cx, c.cy), wrong, CONFIG
    )
    masks = find_segments(geom, _planes(geom), CONFIG)
    assert len(masks) == 1
