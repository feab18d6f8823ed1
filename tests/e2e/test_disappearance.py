"""Discovery by disappearance (Mason 2012, issue 26) through the API, the worker and the
database: a textured box seen in one session and gone in the next, from the same views, is
one ``disappeared`` event with the box's segments; the same box hidden behind another
object, or its place out of view, gives none; a box put where the table was seen empty is
one ``appeared`` event."""

from __future__ import annotations

from collections import Counter
from datetime import UTC, datetime

import numpy as np
import pytest

from tests.helpers.app import process_all
from tests.helpers.scenes import BOX, post_shot, render, table_world
from worker.descriptors import rle_to_mask

DAY_S = 86400.0
BASE = datetime(2026, 12, 14, 9, 0, tzinfo=UTC).timestamp()  # tests.helpers.scenes.frame_parts
EYES = [(3.4, 2.8, 1.45), (3.35, 2.85, 1.45), (3.45, 2.75, 1.45)]
BOX_HERE = (0, 2.25, 1.8, 10.0)
#: a tall panel between the camera and the box
PANEL = {
    "shape": "box",
    "size": [0.05, 0.6, 0.5],
    "appearance": {"kind": "solid", "colors": [[120, 120, 125]]},
}


@pytest.fixture
def world():
    return table_world({"box": BOX, "panel": PANEL})


def _settings(api) -> None:
    r = api.http.put("/v1/maps/scene/settings", headers=api.headers("admin"),
                     json={"keyframes": "all"})  # fmt: skip
    assert r.status_code == 200, r.text


def _session(api, world, objects, *, day: int, eyes=EYES, target=None) -> list[str]:
    ids = []
    for i, eye in enumerate(eyes):
        fid = f"d{day}_{i}"
        shot = render(world, objects, eye=eye, target=target, seed=10 * day + i)
        post_shot(api, shot, fid, day * DAY_S + 2 * i)
        ids.append(fid)
    return ids


def _events(api, day: int) -> list[dict]:
    r = api.http.get("/v1/maps/scene/feature-events", headers=api.headers("operator"),
                     params={"from": str(BASE + day * DAY_S - 3600)})  # fmt: skip
    assert r.status_code == 200, r.text
    return r.json()["data"]


def _changes(api, day: int, method: str) -> list[dict]:
    r = api.http.get("/v1/maps/scene/changes", headers=api.headers("operator"),
                     params={"from": str(BASE + day * DAY_S - 3600),
                             "method": method})  # fmt: skip
    assert r.status_code == 200, r.text
    return r.json()["data"]


def test_a_box_taken_away_is_one_disappeared_event_with_its_segments(api, world):
    _settings(api)
    before = _session(api, world, {1: BOX_HERE}, day=0)
    _session(api, world, {}, day=1)
    process_all(api)
    events = _events(api, 0)
    assert [e["kind"] for e in events] == ["disappeared"], events
    event = events[0]
    assert event["kind"] == "disappeared" and event["method"] == "disappearance"
    assert event["noticed_frame"].startswith("d1_")
    assert {s["frame_id"] for s in event["segments"]} <= set(before)
    assert event["segments"]
    # each segment is the box: most of its box pixels lie on the box in that frame
    for seg in event["segments"]:
        i = before.index(seg["frame_id"])
        truth = render(world, {1: BOX_HERE}, eye=EYES[i], seed=i).rendered.object_ids
        u0, v0, u1, v1 = seg["box"]
        values = truth[v0:v1, u0:u1].reshape(-1)
        assert Counter(values.tolist()).most_common(1)[0][0] == 1
        on_box = np.flatnonzero(truth.reshape(-1) == 1)
        assert (u1 - u0) * (v1 - v0) >= 0.5 * (np.ptp(on_box % truth.shape[1]) *
                                               np.ptp(on_box // truth.shape[1]))  # fmt: skip
    assert abs(event["position"]["x"] - BOX_HERE[1]) < 0.1
    assert abs(event["position"]["y"] - BOX_HERE[2]) < 0.1
    # linked to the pipeline's instance of the box, and in the changes by both methods
    segs = api.http.get(f"/v1/frames/{before[0]}/segments", headers=api.headers("operator"))
    truth = render(world, {1: BOX_HERE}, eye=EYES[0], seed=0).rendered.object_ids
    box_instance = None
    for s in segs.json()["data"]:
        mask = rle_to_mask(s["mask"], truth.shape[1], truth.shape[0])
        if Counter(truth[mask].tolist()).most_common(1)[0][0] == 1:
            box_instance = s["instance_id"]
    assert box_instance is not None and event["instance_id"] == box_instance
    found = _changes(api, 1, "disappearance")
    assert [(c["kind"], c["instance_id"], c["event_id"]) for c in found] == [
        ("disappeared", box_instance, event["event_id"])
    ]
    fused = [c for c in _changes(api, 1, "fused") if c["instance_id"] == box_instance]
    assert len(fused) == 1 and fused[0]["kind"] == "disappeared"


def test_a_box_hidden_behind_another_object_is_no_event(api, world):
    _settings(api)
    _session(api, world, {1: BOX_HERE}, day=0)
    # the box is still there, a panel stands between it and the camera
    _session(api, world, {1: BOX_HERE, 2: (1, 2.75, 2.3, 30.0)}, day=1)
    process_all(api)
    assert _events(api, 0) == []


def test_a_place_out_of_view_is_no_event(api, world):
    _settings(api)
    _session(api, world, {1: BOX_HERE}, day=0)
    # the box is gone, but the camera looks away from the table, at the room's corner
    _session(api, world, {}, day=1, target=(4.6, 3.8, 0.6))
    process_all(api)
    assert _events(api, 0) == []


def test_a_box_put_where_the_table_was_seen_empty_is_one_appeared_event(api, world):
    _settings(api)
    _session(api, world, {}, day=0)
    after = _session(api, world, {1: BOX_HERE}, day=1)
    process_all(api)
    events = _events(api, 0)
    assert [e["kind"] for e in events] == ["appeared"], events
    event = events[0]
    assert event["noticed_frame"] in after
    assert event["segments"] and {s["frame_id"] for s in event["segments"]} <= set(after)
    for seg in event["segments"]:
        i = after.index(seg["frame_id"])
        truth = render(world, {1: BOX_HERE}, eye=EYES[i], seed=10 + i).rendered.object_ids
        u0, v0, u1, v1 = seg["box"]
        assert Counter(truth[v0:v1, u0:u1].reshape(-1).tolist()).most_common(1)[0][0] == 1
    found = _changes(api, 1, "disappearance")
    assert [(c["kind"], c["event_id"]) for c in found] == [("appeared", event["event_id"])]
