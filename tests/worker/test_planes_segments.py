"""Planes and segments on constructed scenes: a box on a table is one segment with the
right dimensions; the table is one plane at its height; the floor is recognised."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from models.poses import pose_matrix
from tests.helpers.scenes import BOX, TABLE, TABLE_HEIGHT, render, table_world
from worker.jobs.documents import plane_doc, plane_from_doc
from worker.pipeline import (
    PipelineConfig,
    PlaneUpdate,
    describe_segment,
    find_segments,
    frame_geometry,
    observe_planes,
    planes_as_seen,
    update_plane_state,
)
from worker.planes import (
    PlaneObservation,
    PlaneState,
    join_bridged,
    matching_planes,
    merge_observation,
    plane_z,
    supporting_plane_index,
)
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
    # its outline (box, mask, pixel count) holds its pixels and is the box too
    outline = masks[0].outline if masks[0].outline is not None else masks[0].pixels
    assert np.isin(masks[0].pixels, outline).all()
    assert (ids[geom.full_pixels(outline)] == 1).mean() > 0.9
    assert d.vfh.shape == (308,) and d.color_hist.sum() == pytest.approx(1.0)
    assert len(d.voxels) > 100 and d.pixel_count == len(geom.full_pixels(outline))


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


def _tilted(pose: np.ndarray, degrees: float) -> np.ndarray:
    """``pose`` in a map frame tilted by ``degrees`` about the x axis through the table."""
    a = np.radians(degrees)
    rot = np.eye(4)
    rot[1:3, 1:3] = [[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]]
    centre = np.eye(4)
    centre[:3, 3] = (TABLE["x"], TABLE["y"], TABLE_HEIGHT)
    return centre @ rot @ np.linalg.inv(centre) @ pose


def test_a_table_off_level_is_one_tilted_plane_and_the_box_keeps_its_height(box_scene):
    """A map frame 2 degrees off level (the 7-Scenes kitchen's table rises 2.5 cm a metre):
    the table is found whole, with its tilt, and only the box stands above it; taken as
    level, the table's far part is more than 1 cm "above" it (the kitchen's table pieces)."""
    shot, _, _ = box_scene
    c = shot.camera
    geom = frame_geometry(
        shot.rendered.color, shot.rendered.depth_mm, 1000.0, (c.fx, c.fy, c.cx, c.cy),
        _tilted(shot.pose, 2.0), CONFIG,
    )  # fmt: skip
    planes = _planes(geom)
    table = [p for p in planes if not p.is_floor]
    assert len(table) == 1 and table[0].anchor is not None
    assert np.degrees(np.arccos(table[0].normal[2])) == pytest.approx(2.0, abs=0.3)
    masks = find_segments(geom, planes, CONFIG)
    assert len(masks) == 1
    d = describe_segment(geom, masks[0], planes[masks[0].plane], 0, CONFIG)
    assert d.dims.height == pytest.approx(0.30, abs=0.01)
    # the whole table is the plane: as large as seen in the level frame
    level_table = [p for p in box_scene[2] if not p.is_floor][0]
    assert table[0].area == pytest.approx(level_table.area, rel=0.03)
    # its own points lie on it; taken as level, its far part is over 1 cm above it
    on_table = shot.rendered.object_ids[:: geom.scale, :: geom.scale].reshape(-1) == 0
    pts = geom.points.reshape(-1, 3)[on_table]
    _, above = supporting_plane_index(pts, table)
    _, above_level = supporting_plane_index(pts, [replace(table[0], anchor=None)])
    ok, ok_level = np.isfinite(above), np.isfinite(above_level)
    assert ok.sum() > 5000 and (above[ok] > 0.01).mean() < 0.01
    assert (above_level[ok_level] > 0.01).mean() > 0.04  # 6.5%: the far part


def test_plane_height_follows_the_tilt_through_the_anchor():
    n = np.array([0.0, -np.sin(np.radians(2.0)), np.cos(np.radians(2.0))])
    hull = convex_hull(np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 2.0], [0.0, 2.0]]))
    plane = PlaneState(1, 0.75, n, hull, 4.0, 1000, anchor=np.array([1.0, 1.0]))
    z = plane_z(plane, np.array([[1.0, 1.0], [1.0, 2.0], [5.0, 0.0]]))
    assert z == pytest.approx(
        [0.75, 0.75 + np.tan(np.radians(2.0)), 0.75 - np.tan(np.radians(2.0))]
    )
    assert plane_z(replace(plane, anchor=None), np.array([[1.0, 2.0]])) == pytest.approx([0.75])
    steep = np.array([0.0, -np.sin(np.radians(8.0)), np.cos(np.radians(8.0))])
    assert plane_z(replace(plane, normal=steep), np.array([[1.0, 2.0]])) == pytest.approx([0.75])
    # two views of different ends of it merge into one plane that still fits both ends
    far = PlaneObservation(0.75 + 0.5 * np.tan(np.radians(2.0)), n, hull, 4.0, 1000, np.arange(3),
                           anchor=np.array([1.0, 1.5]))  # fmt: skip
    assert [p.id for p in matching_planes(far, [plane])] == [1]
    grown = merge_observation(plane, far)
    assert plane_z(grown, np.array([[0.0, 0.0], [2.0, 2.0]])) == pytest.approx(
        plane_z(plane, np.array([[0.0, 0.0], [2.0, 2.0]]))
    )


def test_segments_are_measured_against_the_frame_own_view_of_a_plane():
    """``planes_as_seen``: the frame's largest observation of a plane gives its height and
    tilt, the map keeps the hull; planes it did not see stay as they are; and the anchor
    survives the plane document."""
    n = np.array([0.0, 0.0, 1.0])
    mapped = PlaneState(1, 0.75, n, _obs(0.75, 0, 2).hull, 2.0, 5000, anchor=np.array([1.0, 0.5]))
    unseen = PlaneState(2, 0.40, n, _obs(0.40, 5, 6).hull, 1.0, 5000)
    small = replace(_obs(0.77, 0, 1), point_count=100, anchor=np.array([0.5, 0.5]))
    large = replace(_obs(0.76, 1, 2), point_count=900, anchor=np.array([1.5, 0.5]))
    update = PlaneUpdate([mapped, unseen], set(), {}, [1, 1])
    here = planes_as_seen(update, [small, large], CONFIG)
    assert [p.id for p in here] == [1, 2] and here[1] is unseen
    assert here[0].height == 0.76 and here[0].anchor.tolist() == [1.5, 0.5]
    assert here[0].hull is mapped.hull
    assert (
        planes_as_seen(update, [small, large], replace(CONFIG, frame_plane_heights=False))[0]
        is mapped
    )
    back = plane_from_doc(plane_doc(mapped))
    assert back.anchor.tolist() == [1.0, 0.5] and plane_from_doc(plane_doc(unseen)).anchor is None


def _flat_grid(z: np.ndarray, step: float = 0.01) -> np.ndarray:
    h, w = z.shape
    v, u = np.mgrid[0:h, 0:w]
    return np.dstack([u * step, v * step, z]).astype(np.float64)


def test_a_table_seen_in_two_pieces_around_an_object_is_one_plane():
    z = np.full((40, 60), 0.75)
    z[:, 25:35] = 0.85  # an object standing on the table between the two pieces
    points = _flat_grid(z)
    parts = [np.flatnonzero((np.arange(40 * 60) % 60) < 25),
             np.flatnonzero((np.arange(40 * 60) % 60) >= 35)]  # fmt: skip
    (joined,) = join_bridged(parts, points, 0.75)
    assert len(joined) == len(parts[0]) + len(parts[1])
    # the same two pieces with the floor showing between them: two tables
    z[:, 25:35] = 0.0
    assert len(join_bridged(parts, _flat_grid(z), 0.75)) == 2
