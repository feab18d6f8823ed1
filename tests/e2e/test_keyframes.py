"""Keyframes through the API and the worker (issue 23): a robot standing still is processed
once, until the scene in front of it changes or it moves; the decision and its reason are
in ``GET /v1/frames/{id}``; ``keyframes: all`` processes every frame."""

from __future__ import annotations

import pytest

from tests.helpers.app import process_all
from tests.helpers.scenes import BOX, frame_parts, post_shot, render, table_world

EYE = (3.4, 2.8, 1.45)
BOX_HERE = {1: (0, 2.2, 1.8, 10.0)}


def frame(api, frame_id):
    r = api.http.get(f"/v1/frames/{frame_id}", headers=api.headers("operator"))
    assert r.status_code == 200, r.text
    return r.json()


@pytest.fixture
def world():
    return table_world({"box": BOX})


def test_a_still_robot_skips_frames_until_the_scene_changes_or_it_moves(api, world):
    first = post_shot(api, render(world, BOX_HERE, eye=EYE, seed=0), "k0", 0)
    # the same view, other noise
    same = post_shot(api, render(world, BOX_HERE, eye=EYE, seed=1), "k1", 1)
    post_shot(api, render(world, {}, eye=EYE, seed=2), "k2", 2)  # the box was taken away
    post_shot(api, render(world, {}, eye=EYE, seed=3), "k3", 3)
    post_shot(api, render(world, {}, eye=(3.5, 2.8, 1.45), seed=4), "k4", 4)  # 10 cm further
    post_shot(api, render(world, BOX_HERE, eye=EYE, seed=5), "other", 5, robot_id="r2")
    # decided at ingest: a skipped frame is answered so and queues no job
    assert (first["state"], first["keyframe"]["reason"]) == ("queued", "first") and first["job_id"]
    assert (same["state"], same["job_id"], same["keyframe"]["near_frame_id"]) == (
        "skipped",
        None,
        "k0",
    )
    assert process_all(api) == 4
    got = {fid: frame(api, fid) for fid in ("k0", "k1", "k2", "k3", "k4", "other")}
    states = {fid: (f["state"], f["keyframe"]["reason"]) for fid, f in got.items()}
    assert states == {
        "k0": ("processed", "first"),
        "k1": ("skipped", "near keyframe"),
        "k2": ("processed", "depth changed"),
        "k3": ("skipped", "near keyframe"),
        "k4": ("processed", "moved"),
        "other": ("processed", "first"),  # another robot: its own keyframes
    }
    assert got["k1"]["keyframe"]["near_frame_id"] == "k0"
    assert got["k3"]["keyframe"]["near_frame_id"] == "k2"
    assert got["k4"]["keyframe"]["moved_m"] == pytest.approx(0.1, abs=0.005)
    assert got["k1"]["summary"] is None and got["k1"]["processed_at"]
    segments = api.http.get("/v1/frames/k1/segments", headers=api.headers("operator"))
    assert segments.status_code == 200 and segments.json()["data"] == []


def test_keyframes_all_processes_every_frame(api, world):
    settings = api.http.get("/v1/maps/scene", headers=api.headers("operator"))
    body = {
        **(settings.json()["settings"] if settings.status_code == 200 else {}),
        "keyframes": "all",
    }
    r = api.http.put("/v1/maps/scene/settings", headers=api.headers("admin"), json=body)
    assert r.status_code == 200, r.text
    for i in range(3):
        post_shot(api, render(world, BOX_HERE, eye=EYE, seed=i), f"a{i}", i)
    assert process_all(api) == 3
    for i in range(3):
        got = frame(api, f"a{i}")
        assert (got["state"], got["keyframe"]) == ("processed", None)


def test_a_keyframe_whose_post_failed_is_still_one_when_sent_again(api, world, monkeypatch):
    """A keyframe is recorded only once its frame is stored: a POST that fails on the way
    (the database gone) and is sent again is not compared with itself and skipped."""
    from pymongo.errors import AutoReconnect

    shot = render(world, BOX_HERE, eye=EYE, seed=0)
    store = api.ctx.store
    real_put = store.blobs.put

    def broken(*args, **kw):
        raise AutoReconnect("the database went away")

    monkeypatch.setattr(store.blobs, "put", broken)
    r = api.http.post("/v1/frames", headers=api.headers("robot"), **frame_parts(shot, "f0"))
    assert r.status_code == 503, r.text
    monkeypatch.setattr(store.blobs, "put", real_put)
    again = post_shot(api, shot, "f0", 0)
    assert (again["state"], again["keyframe"]["reason"]) == ("queued", "first")
    assert post_shot(api, render(world, BOX_HERE, eye=EYE, seed=1), "f1", 1)["state"] == "skipped"
