"""Real cluttered scenes (tests/data/mosd-clutter, from mOSD's test split) through the worker's
segmentation: floors on the objects found one to one with the 50-50 rule, where the code
before the cut at concave creases found 3, 4, 0 and 4 of them."""

from __future__ import annotations

from pathlib import Path

import pytest

from bench.metrics import match_one_to_one
from bench.segmentation_explain import explain_scene, segment_scene
from sim.importer import read_mosd

DATA = Path(__file__).resolve().parents[1] / "data" / "mosd-clutter"
SCENES = {scene.name: scene for scene in read_mosd(DATA)}


def _boxes(masks):
    out = []
    for mask in masks.values():
        v, u = mask.nonzero()
        out.append((int(u.min()), int(v.min()), int(u.max()) + 1, int(v.max()) + 1))
    return out


@pytest.mark.parametrize(
    ("name", "objects", "floor"),
    [
        ("test22", 4, 4),  # a box standing on a flat box, beside two others
        ("test34", 5, 5),  # a can standing on a tin among three cups
        ("test42", 4, 3),  # a tower: a bowl upside down, two cans, a tin
        ("test64", 18, 14),  # a cluttered table
    ],
)
def test_real_clutter_is_segmented_object_by_object(name, objects, floor):
    scene = SCENES[name]
    run = segment_scene(scene)
    truth = _boxes(scene.object_masks())
    assert len(truth) == objects
    found = len(match_one_to_one(run.boxes, truth))
    assert found >= floor
    assert len(run.boxes) - found <= 1  # at most one segment that is no object
    # every object not found is explained by the stage that lost it
    misses = explain_scene(scene, run)
    assert len(misses) == objects - found and all(m.cause and m.detail for m in misses)
