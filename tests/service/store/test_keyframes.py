"""The keyframes repository: a robot's latest few keyframes per map, and the one before a
given time."""

from __future__ import annotations

from datetime import UTC, datetime, timedelta

import numpy as np

from service.keyframe_rule import View
from service.store.keyframes import KEPT

T0 = datetime(2026, 12, 14, 10, 0, tzinfo=UTC)


def at(seconds: float) -> float:
    return (T0 + timedelta(seconds=seconds)).timestamp()


def keyframe(fid: str, seconds: float) -> View:
    grid = np.full((3, 4), int(1000 + seconds), dtype=np.uint16)
    pose = np.eye(4)
    pose[0, 3] = seconds
    return View(fid, pose, (1.0, 1.0, 2.0, 1.5, 4, 3), grid, at(seconds))


def test_the_keyframe_before_a_frame_of_the_latest_few(store):
    assert store.keyframes.last("m", "r", at(0)) is None
    for fid, s in [("a", 0), ("b", 10), ("d", 30), ("c", 20), ("e", 40)]:  # c arrives late
        store.keyframes.put("m", "r", keyframe(fid, s))
    store.keyframes.put("m", "other", keyframe("x", 25))

    def before(seconds: float) -> str:
        found = store.keyframes.last("m", "r", at(seconds))
        assert found is not None
        return found.frame_id

    assert KEPT == 4  # a was dropped: the oldest of five
    assert [before(s) for s in (5, 10, 25, 35, 99)] == ["b", "b", "c", "d", "e"]
    got = store.keyframes.last("m", "r", at(21))
    assert got is not None and got.pose[0, 3] == 20 and got.grid[0, 0] == 1020
    assert got.intrinsics == (1.0, 1.0, 2.0, 1.5, 4, 3) and got.stamp == at(20)
    assert store.keyframes.last("m", "other", at(0)).frame_id == "x"  # earlier than all: the first
