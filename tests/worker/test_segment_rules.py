"""The segmentation rules beyond plain connected components, each on a constructed case:
far-side depth edges keep a mug's inside joined to its outside, a base hidden by something
nearer is not "floating", shelf panels and strips are furniture, not objects."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from tests.helpers.scenes import BOWL, RED_MUG, geometry_and_planes, render, table_world
from worker.pipeline import (
    PipelineConfig,
    find_segments,
)
from worker.planes import PlaneState
from worker.polygons import boundary_distance, convex_hull, inside_convex
from worker.segmentation import (
    SegmentMask,
    along_edge,
    base_hidden,
    counted_edges,
    depth_edges,
    footprint_sides,
    is_panel_part,
    is_plate,
    is_strip,
    merge_nested,
    reach_from_camera_side,
    reaches_plane_above,
    reclaim_marks,
    rests_on_other,
    segment_frame,
    thin_from_above,
    top_hidden,
    unmeasured_around,
)

CONFIG = PipelineConfig()


def test_far_side_edges_mark_only_the_farther_pixel_of_a_jump():
    depth = np.full((6, 8), 1.0)
    depth[:, 4:] = 1.5  # a plate at 1 m in front of a wall at 1.5 m
    both = depth_edges(depth)
    far = depth_edges(depth, far_side_only=True, far_width=1)
    assert both[:, 3].all() and both[:, 4].all() and both.sum() == 12
    assert not far[:, 3].any() and far[:, 4].all() and far.sum() == 6
    deep = depth_edges(depth, far_side_only=True)  # two pixels into the far side
    assert not deep[:, :4].any() and deep[:, 4:6].all() and deep.sum() == 12
    mirrored = depth_edges(depth[:, ::-1], far_side_only=True)[:, ::-1]
    assert np.array_equal(mirrored, deep)
    depth[2, 1] = np.nan  # a dropout is an edge either way
    assert depth_edges(depth, far_side_only=True)[2, 1]


def _segment_of(mask: np.ndarray) -> SegmentMask:
    return SegmentMask(np.flatnonzero(mask.reshape(-1)), 0, 0.1)


def test_a_far_segment_takes_back_the_mark_on_its_side_of_the_jump():
    # a box at 1 m (columns 0-3) in front of a box at 1.5 m (columns 4-9): the far box's
    # first two columns are the jump's mark; it gets them back, the near box none of them
    depth = np.full((5, 10), 1.0)
    depth[:, 4:] = 1.5
    marked = depth_edges(depth, far_side_only=True)
    near, far = np.zeros((5, 10), bool), np.zeros((5, 10), bool)
    near[:, :4], far[:, 6:] = True, True
    grown = reclaim_marks([_segment_of(near), _segment_of(far)], marked.reshape(-1), depth)
    assert grown[0].outline is None  # the near box's side of the jump has no mark
    expected = np.zeros((5, 10), bool)
    expected[:, 4:] = True
    assert np.array_equal(grown[1].outline, np.flatnonzero(expected.reshape(-1)))
    assert np.array_equal(grown[1].pixels, _segment_of(far).pixels)  # its own pixels kept
    # one step takes one column of the mark
    one = reclaim_marks([_segment_of(far)], marked.reshape(-1), depth, steps=1)[0]
    first = expected & (np.arange(10) != 4)
    assert np.array_equal(one.outline, np.flatnonzero(first.reshape(-1)))


def test_a_marked_pixel_two_segments_reach_at_once_stays_out():
    depth = np.full((1, 5), 1.5)
    marked = np.zeros(5, bool)
    marked[2] = True
    left, right = np.zeros((1, 5), bool), np.zeros((1, 5), bool)
    left[0, :2], right[0, 3:] = True, True
    grown = reclaim_marks([_segment_of(left), _segment_of(right)], marked, depth)
    assert [g.outline for g in grown] == [None, None]
    # a mark with a jump to the only segment beside it stays out too
    depth[0, 2] = 1.2
    assert reclaim_marks([_segment_of(right)], marked, depth)[0].outline is None


@pytest.mark.parametrize("shape", ["mug", "bowl"])
@pytest.mark.parametrize("eye", [(3.4, 2.8, 1.45), (3.25, 2.95, 1.5), (1.7, 2.9, 1.45)])
def test_open_vessel_seen_from_above_is_one_segment(shape, eye):
    world = table_world({shape: RED_MUG if shape == "mug" else BOWL})
    shot = render(world, {1: (0, 2.75, 2.15, 0.0)}, eye=eye)
    geom, planes = geometry_and_planes(shot, CONFIG)
    masks = find_segments(geom, planes, CONFIG)
    ids = shot.rendered.object_ids[:: geom.scale, :: geom.scale].reshape(-1)
    assert len(masks) == 1
    visible = np.count_nonzero(ids == 1)
    assert np.count_nonzero(ids[masks[0].pixels] == 1) >= 0.8 * visible


def test_nested_piece_joins_only_a_nearer_piece_that_holds_it():
    w = 10
    points = np.full((100, 3), np.nan)
    depth = np.full(100, np.nan)
    outside = np.arange(0, 30)  # rows 0-2: the mug's outside, near
    inside = np.arange(30, 40)  # row 3: its inside, farther, within its box
    points[outside] = np.c_[np.linspace(0, 0.08, 30), np.linspace(0, 0.08, 30), np.full(30, 0.05)]
    points[inside] = np.c_[np.linspace(0.02, 0.06, 10), np.linspace(0.02, 0.06, 10),
                           np.full(10, 0.06)]  # fmt: skip
    depth[outside], depth[inside] = 1.0, 1.05
    assert len(merge_nested([outside, inside], points, depth, w)) == 1
    depth[inside] = 0.95  # nearer: an object in front of a panel stays apart
    assert len(merge_nested([outside, inside], points, depth, w)) == 2
    depth[inside] = 1.05
    points[inside, 2] = 0.3  # above the other one: stacked, not nested
    assert len(merge_nested([outside, inside], points, depth, w)) == 2


def test_a_piece_two_vessels_could_hold_joins_only_the_one_that_covers_more_of_it():
    # a sliver behind two touching objects would chain them into one segment
    w = 10
    points = np.full((40, 3), np.nan)
    depth = np.full(40, np.nan)
    left = np.array([v * w + u for v in range(3) for u in range(5)])
    right = left + 5
    held = np.array([3 * w + u for u in range(3, 7)])
    points[left] = np.c_[np.linspace(0, 0.08, 15), np.linspace(0, 0.08, 15), np.full(15, 0.05)]
    points[right] = points[left] + [0.06, 0.0, 0.0]
    points[held] = np.c_[np.linspace(0.04, 0.08, 4), np.linspace(0.02, 0.06, 4), np.full(4, 0.06)]
    depth[left], depth[right], depth[held] = 1.0, 1.0, 1.05
    merged = merge_nested([left, right, held], points, depth, w)
    assert sorted(sorted(p.tolist()) for p in merged) == sorted(
        [sorted(left.tolist() + held.tolist()), sorted(right.tolist())]
    )


def test_a_box_on_a_box_with_a_few_pixels_of_the_other_is_not_nested():
    # a cut left a few pixels of the upper box in the lower one's piece: its rim (98th
    # percentile) is still the lower box's top, so the upper box (farther, over it) is not
    # its inside
    w = 10
    points = np.full((200, 3), np.nan)
    depth = np.full(200, np.nan)
    lower = np.arange(0, 100)  # rows 0-9: the lower box's side and top, z 0 to 0.10
    upper = np.arange(100, 160)  # rows 10-15: the upper box, z 0.10 to 0.18, behind
    points[lower] = np.c_[np.tile(np.linspace(0, 0.18, 10), 10), np.repeat(
        np.linspace(0, 0.13, 10), 10), np.repeat(np.linspace(0.0, 0.10, 10), 10)]  # fmt: skip
    points[upper] = np.c_[np.tile(np.linspace(0.03, 0.14, 10), 6), np.linspace(0.04, 0.09, 60),
                          np.repeat(np.linspace(0.10, 0.18, 6), 10)]  # fmt: skip
    depth[lower], depth[upper] = 1.0, 1.05
    assert len(merge_nested([lower, upper], points, depth, w)) == 2
    points[lower[:1], 2] = 0.18  # one stray pixel of the upper box's top in the lower piece
    assert len(merge_nested([lower, upper], points, depth, w)) == 2


def test_base_hidden_by_a_nearer_occluder_but_not_over_free_space():
    depth = np.full((20, 10), 3.0)  # far background
    blob = np.array([v * 10 + u for v in range(5, 9) for u in range(3, 7)])
    depth.reshape(-1)[blob] = 1.5
    assert not base_hidden(blob, depth)  # under it one sees farther: floating
    depth[9:, :] = 1.2  # a shelf board's front edge just below, nearer
    assert base_hidden(blob, depth)
    at_bottom = np.array([v * 10 + u for v in range(16, 20) for u in range(3, 7)])
    assert base_hidden(at_bottom, np.full((20, 10), 3.0))  # cut by the image border


def _plane(pid, height, x0, x1, y0, y1):
    hull = convex_hull(np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], float))
    return PlaneState(pid, height, np.array([0, 0, 1.0]), hull, (x1 - x0) * (y1 - y0), 1000)


def test_component_filling_the_gap_to_the_board_above_is_furniture():
    planes = [_plane(1, 0.35, 0, 1, 0, 0.4), _plane(2, 0.78, 0, 1, 0, 0.4)]
    z = np.linspace(0.36, 0.75, 50)
    panel = np.c_[np.full(50, 0.99), np.linspace(0.0, 0.4, 50), z]  # side panel at x = 1
    assert reaches_plane_above(panel, 0, planes)
    bottle = np.c_[np.full(50, 0.5), np.full(50, 0.2), np.linspace(0.36, 0.65, 50)]
    assert not reaches_plane_above(bottle, 0, planes)
    assert not reaches_plane_above(panel, 0, planes[:1])  # no board above


def test_a_panel_rising_past_a_board_seen_only_edge_on_is_furniture():
    """Only the front 15 cm of the top board were ever seen, so its hull does not reach
    over the back panel, which rises from the board below to 5 cm past it."""
    planes = [_plane(1, 0.35, 0, 1, 0, 0.4), _plane(2, 0.78, 0, 1, 0, 0.15)]
    x, z = np.meshgrid(np.linspace(0.1, 0.6, 26), np.linspace(0.36, 0.83, 25))
    back = np.c_[x.ravel(), np.full(x.size, 0.38), z.ravel()]
    assert not inside_convex(back[:, :2], planes[1].hull, margin=-0.05).any()
    assert reaches_plane_above(back, 0, planes)
    # an object whose top is near the board's height, but not a long level edge
    x, z = np.meshgrid(np.linspace(0.3, 0.38, 5), np.linspace(0.36, 0.8, 25))
    tall_box = np.c_[x.ravel(), np.full(x.size, 0.3), z.ravel()]
    assert not reaches_plane_above(tall_box, 0, planes)
    # a panel of another height, and the same panel far from any board at its height
    assert not reaches_plane_above(back[back[:, 2] <= 0.65], 0, planes)
    far = [planes[0], _plane(2, 0.78, 2.0, 3.0, 0, 0.15)]
    assert not reaches_plane_above(back, 0, far)


def test_thin_pieces_seen_from_above_at_a_board_edge_are_furniture():
    """A panel top 2 cm thin at the back edge of a board, seen from 20 degrees above, is
    furniture; a book lying flat looks as thin only from near its own height, and a thin
    piece in the middle of the board is left alone."""
    hull = convex_hull(np.array([[0, 0], [1, 0], [1, 0.4], [0, 0.4]], float))
    x, z = np.meshgrid(np.linspace(0.2, 0.5, 16), np.linspace(0.80, 0.85, 6))
    panel_top = np.c_[x.ravel(), np.full(x.size, 0.39), z.ravel()]
    sides = footprint_sides(panel_top)
    assert sides[0] < 0.03 and sides[1] > 0.25
    above = np.array([0.35, -1.2, 0.85 + np.tan(np.radians(20)) * 1.59])  # 20 deg over the top
    level = np.array([0.35, -1.2, 0.85 + np.tan(np.radians(5)) * 1.59])
    assert thin_from_above(panel_top, sides, hull, above)
    assert not thin_from_above(panel_top, sides, hull, level)  # could be a book's edge
    assert not thin_from_above(panel_top, sides, hull, None)
    middle = panel_top - [0, 0.19, 0]
    assert not thin_from_above(middle, footprint_sides(middle), hull, above)
    # not thin: the top face of a box seen from above gives its footprint depth
    x, y = np.meshgrid(np.linspace(0.2, 0.32, 13), np.linspace(0.26, 0.38, 13))
    box_top = np.c_[x.ravel(), y.ravel(), np.full(x.size, 0.90)]
    assert not thin_from_above(box_top, footprint_sides(box_top), hull, above)


def test_strips_are_not_objects_but_books_are():
    assert is_strip(np.array([0.02, 0.39, 0.04]))  # a panel's top edge above a board
    assert not is_strip(np.array([0.22, 0.16, 0.03]))  # a book lying flat
    assert not is_strip(np.array([0.07, 0.07, 0.12]))  # a can


def test_vertical_plates_are_not_objects_but_boxes_seen_face_on_are():
    assert is_plate((0.02, 0.48), 0.17)  # a back panel below the board above
    assert not is_plate((0.01, 0.19), 0.27)  # a cereal box face-on
    assert not is_plate((0.02, 0.40), 0.05)  # a low ledge: not tall
    assert not is_plate((0.10, 0.45), 0.30)  # not thin
    # the footprint is measured in any direction: a panel at 45 degrees to the map axes
    t = np.linspace(0.0, 0.45, 50)
    diagonal = np.stack([t / np.sqrt(2), t / np.sqrt(2), np.zeros_like(t)], axis=1)
    short, long = footprint_sides(diagonal)
    assert short < 0.01 and long == pytest.approx(0.45, abs=0.01)
    assert is_plate((short, long), 0.2)


def test_points_in_front_of_a_hull_reach_it_only_from_the_camera_side():
    planes = [_plane(1, 0.75, 0, 1, 0, 1)]
    camera = np.array([0.5, -1.0, 1.5])
    points = np.array([
        [0.5, -0.02, 0.80],  # the front of a mug standing at the near edge of the view
        [0.5, 1.02, 0.80],  # a wall just behind the table
        [0.5, -0.20, 0.80],  # farther in front than the reach
        [0.5, -0.02, 0.60],  # below the table
    ])  # fmt: skip
    plane, above = reach_from_camera_side(points, planes, camera, reach_m=0.1)
    assert plane.tolist() == [0, -1, -1, -1]
    assert above[0] == pytest.approx(0.05)


@pytest.mark.parametrize("y", [1.80, 1.84])
def test_a_mug_at_the_bottom_of_the_image_is_found_whole(y):
    """The table in front of the mug is out of view, so the mug's front stands outside the
    table's hull; without the reach it is lost or only its top is found."""
    world = table_world({"mug": RED_MUG})
    shot = render(world, {1: (0, 2.5, y, 30.0)}, eye=(2.5, 1.3, 1.35), target=(2.5, 2.6, 0.75))
    geom, planes = geometry_and_planes(shot, CONFIG)
    ids = shot.rendered.object_ids[:: geom.scale, :: geom.scale].reshape(-1)
    visible = np.count_nonzero(ids == 1)
    assert np.nonzero(ids.reshape(geom.shape) == 1)[0].max() == geom.shape[0] - 1
    masks = find_segments(geom, planes, CONFIG)
    assert len(masks) == 1
    assert np.count_nonzero(ids[masks[0].pixels] == 1) >= 0.8 * visible
    without = find_segments(geom, planes, replace(CONFIG, edge_reach_m=0.0))
    assert all(np.count_nonzero(ids[m.pixels] == 1) < 0.5 * visible for m in without)


def test_boundary_distance_to_the_nearest_edge_inside_or_outside():
    square = convex_hull(np.array([[0, 0], [1, 0], [1, 1], [0, 1]], float))
    d, edge = boundary_distance(np.array([[0.5, 0.5], [1.2, 0.5], [0.5, 0.9]]), square)
    assert d == pytest.approx([0.5, 0.2, 0.1])
    ends = np.roll(square, -1, axis=0)
    top = np.flatnonzero(np.isclose(square[:, 1], 1.0) & np.isclose(ends[:, 1], 1.0))
    assert edge[2] == top[0]  # the edge from (1, 1) to (0, 1)


def test_panels_along_a_board_edge_are_furniture_but_objects_and_the_near_edge_are_not():
    board = _plane(1, 0.82, 0, 1, 0, 0.4).hull
    camera = np.array([0.5, -1.5, 1.3])  # in front of the board, looking at it
    rng = np.random.default_rng(0)

    def cloud(x0, x1, y0, y1):
        return np.c_[rng.uniform(x0, x1, 300), rng.uniform(y0, y1, 300), np.full(300, 0.85)]

    back_panel_top = cloud(0.1, 0.9, 0.38, 0.42)  # 5 cm above the top board, at its back
    side_panel_top = cloud(0.98, 1.02, 0.0, 0.4)
    mug = cloud(0.45, 0.53, 0.15, 0.23)
    at_the_back = cloud(0.45, 0.53, 0.30, 0.38)  # a can pushed to the back: half within 5 cm
    at_the_front = cloud(0.45, 0.53, 0.0, 0.04)  # where the view of the board may end
    counted = counted_edges(board, camera)
    assert along_edge(back_panel_top, board, counted)
    assert along_edge(side_panel_top, board, counted)
    assert not along_edge(mug, board, counted)
    assert not along_edge(at_the_back, board, counted)
    assert not along_edge(at_the_front, board, counted)
    assert along_edge(at_the_front, board)  # without the camera every edge counts


def test_a_panel_at_the_end_of_the_board_seen_in_this_frame_is_furniture():
    """The map's hull of the board reaches 8 cm past its end (pose error over many
    frames); the board as seen in this frame ends at the panel. The camera is 8 degrees
    above the panel's top, too low for ``thin_from_above`` to take it."""
    camera = np.array([0.5, -1.0, 1.07])
    map_board = _plane(1, 0.82, 0, 1, 0, 0.48)
    seen_board = _plane(1, 0.82, 0, 1, 0, 0.4).hull
    h, w = 30, 40
    points = np.full((h, w, 3), np.nan)
    v, u = np.mgrid[5:25, 5:35]  # a panel's top, 20 cm of it, 2-5 cm above the board
    points[v, u] = np.stack(
        [0.2 + 0.2 * (u - 5) / 29, 0.39 + 0.01 * (u % 2), 0.87 - 0.03 * (v - 5) / 19], axis=-1
    )
    depth = np.linalg.norm(points - camera, axis=2)
    masks = segment_frame(points, depth, [map_board], viewpoint=camera, min_points=100)
    assert len(masks) == 1  # the map's hull alone keeps it
    masks = segment_frame(
        points, depth, [map_board], viewpoint=camera, min_points=100, seen_hulls=[[seen_board]]
    )
    assert masks == []
    # where this frame's view of the board ends far inside the map's hull (the image
    # border, an occluder), its edge is not the board's end: a thin object there stays
    points[..., 1] -= 0.2
    depth = np.linalg.norm(points - camera, axis=2)
    view_limited = _plane(1, 0.82, 0, 1, 0, 0.2).hull
    masks = segment_frame(
        points, depth, [map_board], viewpoint=camera, min_points=100, seen_hulls=[[view_limited]]
    )
    assert len(masks) == 1


def test_inside_seen_behind_a_vessels_front_wall_joins_but_a_box_behind_does_not():
    """Seen from the front, a bowl's outside covers only the front half of its footprint
    and its inside lies behind, so their x-y boxes do not overlap."""
    w = 10
    points = np.full((100, 3), np.nan)
    depth = np.full(100, np.nan)
    inside = np.arange(0, 40)  # rows 0-3: the inside, farther, and bigger
    outside = np.arange(40, 70)  # rows 4-6: the front wall, nearer
    points[outside] = np.c_[np.linspace(-0.05, 0.05, 30), np.linspace(-0.05, -0.01, 30),
                            np.linspace(0.0, 0.08, 30)]  # fmt: skip
    points[inside] = np.c_[np.linspace(-0.045, 0.045, 40), np.linspace(0.0, 0.05, 40),
                           np.linspace(0.01, 0.08, 40)]  # fmt: skip
    depth[outside], depth[inside] = 1.0, 1.05
    camera = np.array([0.0, -2.0, 1.5])
    assert len(merge_nested([outside, inside], points, depth, w, viewpoint=camera)) == 1
    assert len(merge_nested([outside, inside], points, depth, w)) == 2  # x-y boxes apart
    points[inside, 2] = np.linspace(0.05, 0.08, 40)  # only its top shows: a box behind
    assert len(merge_nested([outside, inside], points, depth, w, viewpoint=camera)) == 2
    points[inside, 2] = np.linspace(0.01, 0.08, 40)
    points[inside, 1] += 0.1  # farther behind than the front wall is wide
    assert len(merge_nested([outside, inside], points, depth, w, viewpoint=camera)) == 2
    points[inside, 1] -= 0.1
    wall = points[outside].copy()
    narrow = np.array([v * w + u for v in range(4, 9) for u in range(2, 8)])  # columns 2-7
    points[narrow], depth[narrow] = wall, 1.0  # the same wall, seen narrower in the image
    # the farther piece shows on both sides of the nearer one: not framed by a rim
    assert len(merge_nested([narrow, inside], points, depth, w, viewpoint=camera)) == 2


def test_top_hidden_by_the_image_border_or_a_nearer_surface():
    """A 20 x 20 px component at 2 m: its top is seen against a far wall, hidden when it
    reaches the top of the image, or when a nearer board (1.5 m) is just above it."""
    depth = np.full((100, 100), 4.0)
    depth[40:60, 40:60] = 2.0
    pixels = np.flatnonzero((depth == 2.0).reshape(-1))
    assert not top_hidden(pixels, depth)
    board = depth.copy()
    board[35:38, 30:70] = 1.5  # 2 rows of far-side masking between, within reach
    assert top_hidden(pixels, board)
    high = np.full((100, 100), 4.0)
    high[0:20, 40:60] = 2.0
    assert top_hidden(np.flatnonzero((high == 2.0).reshape(-1)), high)
    half = depth.copy()
    half[35:38, 40:48] = 1.5  # over 8 of its 20 columns: most of the top is seen
    assert not top_hidden(pixels, half)


def test_unmeasured_around_counts_the_ring_without_depth():
    """A 10 x 10 px component and its 4 px ring (18 x 18 less 10 x 10: 224 px): all
    measured; the ring's 4 rows above it without depth; nothing but the component
    measured; and at the image corner only the part of the ring inside the image counts."""
    depth = np.full((50, 50), 2.0)
    pixels = np.flatnonzero(np.pad(np.ones((10, 10), bool), 20).reshape(-1))
    assert unmeasured_around(pixels, depth, radius_px=4) == 0.0
    holes = depth.copy()
    holes[16:20, 16:34] = np.nan  # the 4 rows above it, across the ring's width
    assert unmeasured_around(pixels, holes, radius_px=4) == pytest.approx(72 / 224)
    only = np.full((50, 50), np.nan)
    only[20:30, 20:30] = 2.0
    assert unmeasured_around(pixels, only, radius_px=4) == 1.0
    corner = np.flatnonzero(np.pad(np.ones((10, 10), bool), ((0, 40), (0, 40))).reshape(-1))
    corner_holes = depth.copy()
    corner_holes[10:14, 0:14] = np.nan  # the 4 rows below it: 56 of its 14 x 14 - 100 = 96
    assert unmeasured_around(corner, corner_holes, radius_px=4) == pytest.approx(56 / 96)


def _slab(x0, x1, y0, y1, z0, z1, n=12):
    """Points on the faces of an axis-aligned box, as a flat (N, 3) array."""
    xs, ys, zs = np.linspace(x0, x1, n), np.linspace(y0, y1, n), np.linspace(z0, z1, n)
    top = np.array([(x, y, z1) for x in xs for y in ys])
    front = np.array([(x, y0, z) for x in xs for z in zs])
    return np.vstack([top, front])


def test_a_box_on_a_box_rests_on_it_and_a_blob_over_nothing_does_not():
    lower = _slab(0.0, 0.3, 0.0, 0.2, 0.75, 0.85)  # its top at 0.85
    upper = _slab(0.05, 0.15, 0.05, 0.15, 0.86, 0.95)
    taller = _slab(0.16, 0.3, 0.0, 0.2, 0.75, 1.1)  # a neighbour rising past the base
    points = np.vstack([lower, upper, taller])
    a, b = len(lower), len(lower) + len(upper)
    lo, up, tall = np.arange(a), np.arange(a, b), np.arange(b, len(points))
    assert rests_on_other(up, points, [lo])
    assert not rests_on_other(up, points, [tall])  # a side, not a top, under its base
    floating = _slab(0.05, 0.15, 0.05, 0.15, 1.0, 1.05)
    points = np.vstack([lower, floating])
    assert not rests_on_other(np.arange(a, len(points)), points, [lo])


def _tin_on_a_cup(cup_x: tuple[float, float], tin_depth: float = 1.0):
    """A 12 x 12 image: a wide tin (rows 0-5, base at z 0.10) over a cup (rows 6-11,
    columns 4-7) whose visible top is 4.5 cm lower, the rest hidden by the tin's overhang.
    Returns (points, depth, tin pixels, cup pixels)."""
    h = w = 12
    points = np.full((h * w, 3), np.nan)
    depth = np.full((h, w), 3.0)  # the room behind
    tin = np.array([v * w + u for v in range(6) for u in range(w)])
    cup = np.array([v * w + u for v in range(6, h) for u in range(4, 8)])
    tv, tu = np.divmod(tin, w)
    points[tin] = np.c_[tu / (w - 1) * 0.2, 0.05 + tv / 5 * 0.1, 0.18 - tv / 5 * 0.08]
    cv, cu = np.divmod(cup, w)
    points[cup] = np.c_[cup_x[0] + (cu - 4) / 3 * (cup_x[1] - cup_x[0]), np.full(len(cup), 0.1),
                        0.055 - (cv - 6) / 5 * 0.055]  # fmt: skip
    depth.reshape(-1)[tin], depth.reshape(-1)[cup] = tin_depth, 1.08
    return points, depth, tin, cup


def test_an_object_hiding_the_top_it_stands_on_rests_on_it():
    points, depth, tin, cup = _tin_on_a_cup((0.08, 0.12))
    assert not rests_on_other(tin, points, [cup])  # the cup's visible top is 4.5 cm lower
    assert rests_on_other(tin, points, [cup], depth_m=depth)  # ... because the tin hides it
    points, depth, tin, cup = _tin_on_a_cup((0.08, 0.12), tin_depth=1.2)
    assert not rests_on_other(tin, points, [cup], depth_m=depth)  # behind it: hides nothing
    points, depth, tin, cup = _tin_on_a_cup((-0.1, 0.3))  # a panel's edge, 40 cm long
    assert not rests_on_other(tin, points, [cup], depth_m=depth)


def test_thin_long_parts_of_a_cut_piece_are_panels():
    assert is_panel_part((0.02, 0.3))  # the top edge of a back panel
    assert not is_panel_part((0.02, 0.08))  # short: a handle, a lid's rim
    assert not is_panel_part((0.06, 0.3))  # a box lying on its side
    assert is_panel_part((0.04, 0.3), max_thin_m=0.05)  # widened by the noise at range
