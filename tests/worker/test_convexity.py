"""Local convexity (LCCP) on constructed geometry: adjacency verdicts on known patches, the
patch size from the noise model, the merge of small parts, and the cut of touching and
stacked objects in rendered scenes through the real pipeline."""

from __future__ import annotations

import numpy as np
import pytest

from tests.helpers.scenes import TABLE_HEIGHT, render, segment_objects, table_world
from worker.convexity import (
    Patches,
    convex_edges,
    convex_groups,
    patch_size_m,
    planar_cuts,
    split_concave,
    surface_patches,
)
from worker.pipeline import (
    PipelineConfig,
)

CONFIG = PipelineConfig()


def _patches(centroids, normals, edges, *, size=30, sigma_deg=1.0, contact=None) -> Patches:
    c = np.asarray(centroids, float)
    n = np.asarray(normals, float)
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    e = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    k = len(c)
    return Patches(
        pixels=np.arange(k), label=np.arange(k), centroid=c, normal=n,
        normal_sigma=np.full(k, np.radians(sigma_deg)), size=np.full(k, size),
        edges=e, contact=np.asarray(contact if contact is not None else [5] * len(e)),
        filled=np.arange(k),
    )  # fmt: skip


def test_a_ridge_joins_and_a_crease_does_not():
    # two faces at 90 degrees: a box's edge seen from outside (convex) ...
    ridge = _patches([[-0.01, 0, -0.01], [0.01, 0, -0.01]], [[-1, 0, 1], [1, 0, 1]], [[0, 1]])
    # ... and the same faces seen from inside: a box standing against a wall (concave)
    crease = _patches([[-0.01, 0, 0.01], [0.01, 0, 0.01]], [[1, 0, 1], [-1, 0, 1]], [[0, 1]])
    assert convex_edges(ridge).tolist() == [True]
    assert convex_edges(crease).tolist() == [False]


def test_a_slight_concave_bend_within_the_tolerance_joins():
    bend = np.radians(6.0)  # below the paper's 10 degrees
    p = _patches([[-0.01, 0, 0], [0.01, 0, 0]],
                 [[np.sin(bend / 2), 0, 1], [-np.sin(bend / 2), 0, 1]], [[0, 1]])  # fmt: skip
    assert convex_edges(p).tolist() == [True]
    assert convex_edges(p, concavity_tolerance_deg=2.0, noise_sigmas=0.0).tolist() == [False]


def test_uncertain_normals_widen_the_tolerance():
    bend = np.radians(14.0)
    normals = [[np.sin(bend / 2), 0, 1], [-np.sin(bend / 2), 0, 1]]
    p = _patches([[-0.01, 0, 0], [0.01, 0, 0]], normals, [[0, 1]], sigma_deg=3.0)
    assert convex_edges(p).tolist() == [True]  # 10 + 2 * sqrt(2) * 3 = 18.5 deg
    assert convex_edges(p, noise_sigmas=0.0).tolist() == [False]


def test_a_smooth_concave_bowl_stays_joined_but_a_crease_between_flats_is_cut():
    # a concave arc of seven patches, 20 degrees apart: each pair is beyond the tolerance,
    # but inside the arc the bend goes on either side (a bowl's inside); at its two ends
    # it does on one side only, and the small-part merge joins such a last patch
    angles = np.radians([-60, -40, -20, 0, 20, 40, 60])
    r = 0.06
    centres = np.c_[r * np.sin(angles), np.zeros(7), r - r * np.cos(angles)]
    normals = np.c_[-np.sin(angles), np.zeros(7), np.cos(angles)]
    chain = [[k, k + 1] for k in range(6)]
    bowl = _patches(centres, normals, chain)
    assert convex_edges(bowl, noise_sigmas=0.0).tolist() == [False] + [True] * 4 + [False]
    # two flat faces meeting at one concave 40-degree crease: the middle adjacency is cut
    flat = np.radians([-20, -20, 20, 20])
    xs = np.array([-0.03, -0.01, 0.01, 0.03])
    crease = _patches(np.c_[xs, np.zeros(4), np.abs(xs) * np.tan(np.radians(20))],
                      np.c_[-np.sin(flat), np.zeros(4), np.cos(flat)],
                      [[0, 1], [1, 2], [2, 3]])  # fmt: skip
    assert convex_edges(crease, noise_sigmas=0.0).tolist() == [True, False, True]


def _two_cans(lid_contact: int = 5, creases: int = 3) -> tuple[Patches, np.ndarray]:
    """Two objects side by side along x, touching at x = 0: each a lid patch at z = 0.10
    (A at x = -0.02, B at +0.02, joined flat across the contact) over a column of wall
    patches; the walls facing each other meet in a concave groove (``creases`` adjacencies
    down it). Returns the patches and LCCP's joins: inside each object, and lid to lid."""
    zs = [0.07, 0.05, 0.03][:creases]
    centroids = [[-0.02, 0, 0.10], [0.02, 0, 0.10]]
    normals = [[0, 0, 1], [0, 0, 1]]
    for z in zs:
        centroids += [[-0.01, 0, z], [0.01, 0, z]]
        normals += [[1, 0, 1], [-1, 0, 1]]
    edges, join, contact = [[0, 1]], [True], [lid_contact]  # the lids: a flat join
    for k in range(len(zs)):
        a, b = 2 + 2 * k, 3 + 2 * k
        edges += [[a, b], [a - 2, a] if k else [0, a], [b - 2, b] if k else [1, b]]
        join += [False, True, True]  # the groove; each object's wall joined upwards
        contact += [5, 5, 5]
    return _patches(centroids, normals, edges, contact=contact), np.array(join)


def test_a_plane_through_the_groove_cuts_the_flat_join_of_two_touching_objects():
    patches, join = _two_cans()
    assert convex_edges(patches).tolist() == join.tolist()  # LCCP's own verdicts
    assert len(set(convex_groups(patches, join).tolist())) == 1  # one object to LCCP
    cut = planar_cuts(patches, join, tolerance_m=0.02, reach_m=0.04, min_part_pixels=100)
    assert cut.tolist() == [False] + join[1:].tolist()  # only the lids' join is removed
    group = convex_groups(patches, cut)
    assert len(set(group[0::2].tolist())) == 1 and len(set(group[1::2].tolist())) == 1
    assert group[0] != group[1]


def test_a_planar_cut_needs_mostly_creases_and_two_large_parts():
    # one crease against a join twice its length: the boundary is mostly joined
    patches, join = _two_cans(lid_contact=10, creases=1)
    assert planar_cuts(patches, join, tolerance_m=0.02, reach_m=0.04).tolist() == join.tolist()
    # the parts (4 patches of 30 pixels each) smaller than asked: a sliver, not an object
    patches, join = _two_cans()
    kept = planar_cuts(patches, join, tolerance_m=0.02, reach_m=0.04, min_part_pixels=121)
    assert kept.tolist() == join.tolist()
    # a single convex object: no crease, nothing to cut
    ridge = _patches([[-0.01, 0, -0.01], [0.01, 0, -0.01]], [[-1, 0, 1], [1, 0, 1]], [[0, 1]])
    assert planar_cuts(ridge, np.array([True]), tolerance_m=0.02, reach_m=0.04).tolist() == [
        True
    ]


def test_patches_grow_with_range_from_the_noise_model():
    fx = 262.5  # 320x240
    assert patch_size_m(0.6, fx) == pytest.approx(0.02)  # the floor
    sizes = [patch_size_m(d, fx) for d in (1.0, 1.5, 2.0, 3.0)]
    assert sizes == sorted(sizes) and sizes[-1] > 0.06
    # the normal of such a patch is good to the asked error: sigma sqrt(12) p / L^2
    d, size = 3.0, patch_size_m(3.0, fx)
    sigma = 0.0012 + 0.0019 * (d - 0.4) ** 2
    assert np.degrees(sigma * np.sqrt(12) * (d / fx) / size**2) == pytest.approx(5.0)


def test_small_parts_join_the_neighbour_they_share_most_boundary_with():
    # a chain 0 - 1 - 2 - 3 cut everywhere; sizes 100, 10, 100, 100; patch 1 touches
    # patch 2 along 8 pixels and patch 0 along 2
    p = _patches(np.zeros((4, 3)), np.tile([0, 0, 1.0], (4, 1)), [[0, 1], [1, 2], [2, 3]],
                 contact=[2, 8, 5])  # fmt: skip
    p = Patches(**{**p.__dict__, "size": np.array([100, 10, 100, 100])})
    group = convex_groups(p, np.array([False, False, False]), min_size=50)
    assert group[1] == group[2] and len({group[0], group[2], group[3]}) == 3


def test_patches_cover_a_region_with_connected_lattice_cells():
    h, w = 20, 30
    v, u = np.mgrid[0:h, 0:w]
    points = np.dstack([u * 0.004, v * 0.004, np.zeros((h, w))])
    normals = np.dstack([np.zeros((h, w)), np.zeros((h, w)), np.ones((h, w))])
    region = np.full((h, w), -1)
    region[2:18, 3:27] = 0
    normals[10, 10] = np.nan  # a pixel without a normal still belongs to a patch
    p = surface_patches(points, normals, region, seed_px=5, seed_m=0.02)
    assert len(p.pixels) == 16 * 24 - 1 and p.count >= 15
    assert (p.filled.reshape(h, w)[region >= 0] >= 0).all()
    assert (p.filled.reshape(h, w)[region < 0] == -1).all()
    assert np.allclose(p.normal, [0, 0, 1], atol=1e-6) and len(p.edges) > p.count


def test_a_piece_too_narrow_for_five_patches_is_kept_whole():
    h, w = 40, 40
    points = np.full((h, w, 3), np.nan)
    normals = np.full((h, w, 3), np.nan)
    depth = np.full((h, w), 1.0)
    pieces = [np.arange(w * 5, w * 9)]  # four rows: under five 5-pixel patches
    assert split_concave(pieces, points, normals, depth, 262.5)[0] is pieces[0]


# -- touching and stacked objects, rendered -------------------------------------------------
BOX = {"shape": "box", "size": [0.24, 0.16, 0.10],
       "appearance": {"kind": "print", "colors": [[40, 60, 160], [235, 235, 230]]}}
SMALL_BOX = {"shape": "box", "size": [0.14, 0.10, 0.09],
             "appearance": {"kind": "solid", "colors": [[220, 120, 30]]}}
TALL_BOX = {"shape": "box", "size": [0.12, 0.08, 0.22],
            "appearance": {"kind": "print", "colors": [[200, 40, 40], [245, 245, 240]]}}
CAN = {"shape": "cylinder", "size": [0.066, 0.066, 0.12],
       "appearance": {"kind": "label", "colors": [[200, 200, 205], [190, 30, 35]],
                      "band": [0.15, 0.85]}}
BOOK = {"shape": "book", "size": [0.24, 0.17, 0.03],
        "appearance": {"kind": "two_tone", "colors": [[170, 30, 40], [240, 235, 220]],
                       "split": 0.9}}  # fmt: skip
X, Y = 2.5, 2.0
FRONT, RIGHT, LEFT = (2.5, 1.0, 1.45), (3.2, 1.2, 1.4), (1.8, 1.2, 1.5)


def _objects_per_segment(world, objects, eye) -> list[dict[int, int]]:
    """Per segment found, the pixels of each true object it holds."""
    shot = render(world, objects, eye=eye, target=(X, Y, TABLE_HEIGHT + 0.05))
    return segment_objects(shot, CONFIG)


def _one_object_each(segments: list[dict[int, int]], objects: set[int]) -> bool:
    """Every object is most of exactly one segment, and no segment is most of two."""
    owner = {}
    for s in segments:
        main = max(s, key=s.get)
        if main in owner or sum(s.values()) and s[main] < 0.85 * sum(s.values()):
            return False
        owner[main] = s
    return set(owner) == objects


@pytest.mark.parametrize("eye", [RIGHT, LEFT])
def test_a_box_on_a_box_is_two_segments(eye):
    world = table_world({"box": BOX, "small": SMALL_BOX})
    objects = {1: (0, X, Y, 10.0), 2: (1, X, Y + 0.01, -15.0, TABLE_HEIGHT + 0.10)}
    assert _one_object_each(_objects_per_segment(world, objects, eye), {1, 2})


def test_a_tall_box_and_a_low_box_touching_side_by_side_are_two_segments():
    world = table_world({"tall": TALL_BOX, "small": SMALL_BOX})
    objects = {1: (0, X - 0.06, Y, 0.0), 2: (1, X + 0.07, Y, 0.0)}
    assert _one_object_each(_objects_per_segment(world, objects, FRONT), {1, 2})


@pytest.mark.parametrize("eye", [FRONT, RIGHT, LEFT])
def test_a_can_in_front_of_a_box_is_its_own_segment(eye):
    world = table_world({"box": BOX, "can": CAN})
    objects = {1: (0, X, Y + 0.1, 0.0), 2: (1, X, Y - 0.02, 0.0)}
    segments = _objects_per_segment(world, objects, eye)
    cans = [s for s in segments if 2 in s]
    assert len(cans) == 1 and 1 not in cans[0]  # the box may be two visible pieces


@pytest.mark.parametrize("eye", [FRONT, RIGHT])
def test_a_pile_of_a_book_a_box_on_it_and_a_can_on_the_box_is_three_segments(eye):
    world = table_world({"book": BOOK, "box": SMALL_BOX, "can": CAN})
    objects = {1: (0, X, Y, 20.0), 2: (1, X - 0.02, Y, 0.0, TABLE_HEIGHT + 0.03),
               3: (2, X, Y, 0.0, TABLE_HEIGHT + 0.12)}  # fmt: skip
    segments = _objects_per_segment(world, objects, eye)
    mains = sorted(max(s, key=s.get) for s in segments)
    assert set(mains) == {1, 2, 3}  # each is found (the book may be two pieces)
    assert all(s[max(s, key=s.get)] >= 0.85 * sum(s.values()) for s in segments)


def test_three_cans_touching_in_a_row_are_three_segments():
    """Their lids touch at one height (a flat join LCCP keeps); the planar cut through the
    grooves between their walls removes it (``planar_cuts``)."""
    world = table_world({"a": CAN, "b": CAN, "c": CAN})
    objects = {1: (0, X - 0.066, Y, 0.0), 2: (1, X, Y, 0.0), 3: (2, X + 0.066, Y, 0.0)}
    assert _one_object_each(_objects_per_segment(world, objects, FRONT), {1, 2, 3})


def test_two_boxes_flush_side_by_side_are_two_segments():
    """One box to the geometry; their palettes part them (``worker.colour_cut``)."""
    other = {**TALL_BOX, "appearance": {"kind": "solid", "colors": [[50, 80, 190]]}}
    world = table_world({"a": TALL_BOX, "b": other})
    objects = {1: (0, X - 0.06, Y, 0.0), 2: (1, X + 0.06, Y, 0.0)}
    assert _one_object_each(_objects_per_segment(world, objects, FRONT), {1, 2})


@pytest.mark.parametrize("eye", [FRONT, RIGHT, LEFT])
def test_a_single_mug_with_its_handle_and_inside_is_one_segment(eye):
    mug = {"shape": "mug", "size": [0.11, 0.08, 0.10],
           "appearance": {"kind": "solid", "colors": [[190, 30, 35]]}}  # fmt: skip
    segments = _objects_per_segment(table_world({"mug": mug}), {1: (0, X, Y, 30.0)}, eye)
    assert len(segments) == 1 and set(segments[0]) == {1}
