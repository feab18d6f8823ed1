"""The changes query leaves out an instance of one segment whose place a later frame had
in sight without segmenting it again (``service.queries.noise``): constructed views, a
camera at the origin looking along +z."""

from __future__ import annotations

import numpy as np

from models.world import ObjectDoc
from service.queries import MIN_CHANGE_SIGHTINGS, noise

INTRINSICS = {"fx": 525.0, "fy": 525.0, "cx": 320.0, "cy": 240.0, "width": 640, "height": 480}
POSE = {"position": {"x": 0.0, "y": 0.0, "z": 0.0},
        "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}}  # fmt: skip
AWAY = {**POSE, "orientation": {"x": 0.0, "y": 1.0, "z": 0.0, "w": 0.0}}  # looking along -z
SEEN = {"stamp": 100.0, "position": {"x": 0.0, "y": 0.0, "z": 2.0}}
TABLE = np.full((30, 40), 2000, np.uint16)  # a reading at the place: in sight


def _doc(sightings: int) -> ObjectDoc:
    return ObjectDoc(id=1, seq=1, created_at=0.0, first_seen=SEEN, last_seen=SEEN,
                     sightings=sightings)  # fmt: skip


def _frame(stamp: float, pose: dict = POSE) -> dict:
    return {"stamp": stamp, "pose": pose, "intrinsics": INTRINSICS, "depth_grid": TABLE}


def test_one_segment_and_a_later_look_without_it_is_noise():
    assert noise(_doc(1), SEEN, [_frame(160.0), _frame(130.0)])


def test_seen_twice_or_not_looked_at_again_is_kept():
    assert not noise(_doc(MIN_CHANGE_SIGHTINGS), SEEN, [_frame(160.0)])
    assert not noise(_doc(1), SEEN, [_frame(160.0, AWAY)])  # looked elsewhere
    assert not noise(_doc(1), SEEN, [_frame(90.0)])  # only before its sighting
    assert not noise(_doc(1), SEEN, [])


def test_for_a_disappearance_an_earlier_look_without_it_counts_too():
    """An object that was there all along was in sight before its one sighting as well;
    the sighting's own frame, and looks elsewhere, do not count."""
    assert noise(_doc(1), SEEN, [_frame(90.0)], before=True)
    assert noise(_doc(1), SEEN, [_frame(160.0, AWAY), _frame(90.0)], before=True)
    assert not noise(_doc(1), SEEN, [_frame(100.0), _frame(90.0, AWAY)], before=True)
    assert not noise(_doc(MIN_CHANGE_SIGHTINGS), SEEN, [_frame(90.0)], before=True)
