"""``--explain`` on constructed scenes whose loss is known: the first stage that lost each
missed object, and the crops drawn for them."""

from __future__ import annotations

from bench.segmentation_explain import SceneRun, cause_table, explain_objects
from tests.helpers.scenes import TABLE_HEIGHT, geometry_and_planes, render, table_world
from worker.descriptors import pixel_box
from worker.pipeline import (
    PipelineConfig,
    find_segments,
)
from worker.segmentation import SegmentTrace

CONFIG = PipelineConfig()
TALL = {"shape": "box", "size": [0.12, 0.08, 0.22],
        "appearance": {"kind": "print", "colors": [[200, 40, 40], [245, 245, 240]]}}
EYE, AT = (2.5, 1.0, 1.45), (2.5, 2.0, TABLE_HEIGHT + 0.05)


def _explain(world, objects):
    shot = render(world, objects, eye=EYE, target=AT)
    geom, planes = geometry_and_planes(shot, CONFIG)
    trace = SegmentTrace()
    masks = find_segments(geom, planes, CONFIG, trace=trace)
    width = shot.rendered.object_ids.shape[1]
    boxes = [pixel_box(geom.full_pixels(m.pixels), width) for m in masks]
    truth = {k: shot.rendered.object_ids == k for k in objects}
    return explain_objects("scene", truth, SceneRun(geom, masks, trace, boxes))


def test_two_boxes_of_one_print_flush_side_by_side_are_explained_as_merged():
    # neither the geometry nor the colour tells them apart (two palettes would:
    # ``worker.colour_cut``)
    world = table_world({"a": TALL, "b": TALL})
    misses = _explain(world, {1: (0, 2.44, 2.0, 0.0), 2: (1, 2.56, 2.0, 0.0)})
    assert {m.label for m in misses} <= {1, 2} and misses
    assert all(m.cause in ("merged", "taken") for m in misses)
    merged = [m for m in misses if m.cause == "merged"]
    assert all(str(3 - m.label) in m.detail for m in merged)  # names the neighbour


def test_an_object_with_a_face_wider_than_the_limit_is_masked_and_found_ones_not_listed():
    big = {**TALL, "size": [0.8, 0.25, 0.15]}
    can = {"shape": "cylinder", "size": [0.066, 0.066, 0.12],
           "appearance": {"kind": "solid", "colors": [[190, 30, 35]]}}  # fmt: skip
    world = table_world({"big": big, "can": can})
    misses = _explain(world, {1: (0, 2.5, 2.15, 0.0), 2: (1, 2.5, 1.85, 0.0)})
    # its 0.8 m front is a structure to ``vertical_structures`` (a wall, a cupboard door)
    assert [(m.label, m.cause) for m in misses] == [(1, "masked")]
    assert "masked" in misses[0].detail and not misses[0].on_object
    assert cause_table(misses)["masked"] == 1 and sum(cause_table(misses).values()) == 1


def test_an_object_on_a_table_too_small_for_a_plane_has_no_plane():
    world = table_world({"box": TALL})
    world = world.__class__(**{**world.__dict__, "furniture": tuple(
        f.__class__(**{**f.__dict__, "width": 0.3, "depth": 0.3}) for f in world.furniture)})
    misses = _explain(world, {1: (0, 2.5, 2.0, 0.0)})
    assert [(m.label, m.cause) for m in misses] == [(1, "no_plane")]
    assert misses[0].detail == "the frame has no supporting plane" or "over a plane" in (
        misses[0].detail)
