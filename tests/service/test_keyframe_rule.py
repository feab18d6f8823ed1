"""The keyframe rule (service/keyframe_rule.py) on constructed depth grids: first frame, moved,
turned, unchanged, noise only, an object gone while the camera stood still."""

from __future__ import annotations

import math

import numpy as np
import pytest

from models.frames import KeyframeDecision
from models.poses import pose_matrix
from service import keyframe_rule as kf

INTR = (100.0, 100.0, 80.0, 60.0, 160, 120)  # one pixel a cell: 120 x 160 grid
RULE = kf.KeyframeRule()


def wall(mm: int = 2000) -> np.ndarray:
    return np.full(kf.KEYFRAME_GRID_SHAPE, mm, dtype=np.uint16)


def pose(x: float = 0.0, yaw_deg: float = 0.0) -> np.ndarray:
    half = math.radians(yaw_deg) / 2  # about the camera's y axis (image down)
    return pose_matrix((x, 0.0, 0.0), (0.0, math.sin(half), 0.0, math.cos(half)))


def view(frame_id: str, grid: np.ndarray, p: np.ndarray | None = None) -> kf.View:
    return kf.View(frame_id, pose() if p is None else p, INTR, grid)


def test_the_first_frame_of_a_robot_is_a_keyframe():
    first = KeyframeDecision(processed=True, reason="first")
    assert kf.decide(view("a", wall()), None, RULE) == first


def test_moved_or_turned_beyond_the_thresholds_is_a_keyframe():
    key = view("k", wall())
    moved = kf.decide(view("b", wall(), pose(x=0.06)), key, RULE)
    got = (moved.processed, moved.reason, moved.near_frame_id, moved.moved_m)
    assert got == (True, "moved", "k", 0.06)
    turned = kf.decide(view("c", wall(), pose(yaw_deg=6.0)), key, RULE)
    assert (turned.processed, turned.reason) == (True, "turned")
    assert turned.turned_deg == pytest.approx(6.0, abs=1e-3)


def test_the_same_view_with_sensor_noise_is_skipped_near_its_keyframe():
    rng = np.random.default_rng(0)

    def noisy() -> np.ndarray:
        return np.round(wall() + rng.normal(0, 1000 * kf.noise_m(2.0), wall().shape))

    key = view("k", noisy().astype(np.uint16))
    got = kf.decide(view("b", noisy().astype(np.uint16), pose(x=0.01)), key, RULE)
    assert (got.processed, got.reason, got.near_frame_id) == (False, "near keyframe", "k")
    assert got.depth_changed is not None and got.depth_changed <= RULE.depth_share


def test_an_object_gone_while_the_camera_stood_still_makes_a_keyframe():
    """A box 30 cm in front of the wall in the keyframe, 7 x 7 cells, is gone in the next
    frame: the 5 x 5 cells inside its border disagree (the neighbourhood test forgives a
    cell's shift at edges)."""
    before = wall()
    before[50:57, 70:77] = 1700
    key = view("k", before)
    got = kf.decide(view("b", wall()), key, RULE)
    assert (got.processed, got.reason) == (True, "depth changed")
    assert got.depth_changed == pytest.approx(25 / wall().size, abs=1e-5)
    # the same view with the box still there is skipped
    assert not kf.decide(view("c", before.copy()), key, RULE).processed


def test_a_view_the_keyframe_barely_saw_is_a_keyframe():
    sparse = np.zeros(kf.KEYFRAME_GRID_SHAPE, dtype=np.uint16)
    sparse[:10] = 2000  # the keyframe read only the top rows
    got = kf.decide(view("b", wall()), view("k", sparse), RULE)
    assert (got.processed, got.reason) == (True, "too little overlap")


def test_prediction_moves_readings_into_the_new_camera():
    """A wall 2 m ahead seen from 0.5 m closer reads 1.5 m; a reading seen from beside
    lands where the camera's geometry puts it."""
    key = view("k", wall())
    closer = pose_matrix((0.0, 0.0, 0.5), (0.0, 0.0, 0.0, 1.0))
    predicted = kf.predict(key, closer, kf.KEYFRAME_GRID_SHAPE)
    inner = predicted[20:100, 30:130]
    assert np.allclose(inner[inner > 0], 1.5)
    one = np.zeros(kf.KEYFRAME_GRID_SHAPE, dtype=np.uint16)
    one[60, 80] = 2000  # the pixel centre (80.5, 60.5): 1 cm right of the axis at 2 m
    shifted = kf.predict(view("k", one), pose(x=-0.1), kf.KEYFRAME_GRID_SHAPE)
    row, col = np.argwhere(shifted > 0)[0]
    assert (row, col) == (60, 85)  # 11 cm right at 2 m: 5.5 pixels, u = 85.5


def test_a_still_view_long_after_its_keyframe_is_one_again():
    key = kf.View("k", pose(), INTR, wall(), 100.0)
    soon = kf.decide(kf.View("b", pose(), INTR, wall(), 109.0), key, RULE)
    later = kf.decide(kf.View("c", pose(), INTR, wall(), 110.0), key, RULE)
    assert (soon.processed, later.processed, later.reason) == (False, True, "interval")
