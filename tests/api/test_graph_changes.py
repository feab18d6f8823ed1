"""The graph's changes (``service.queries.WorldQueries.graph_changes``): an instance seen
again after an absence is new in its window (an object brought back to where it stood
before, whose old instance Mason 2014's association takes up again): it appeared, or, with
another instance of its class gone, moved; an instance of one segment does not appear on
its own.

Constructed on the real database, through the HTTP API: a camera at the origin looking
along +z, place P at the image centre 2 m away, place Q 0.5 m to its right; windows of
1,000 s (stamps in seconds after T). Each frame's depth grid reads 1.95 m (an object's
front) where an object stands and 2.5 m (the wall behind) where none does."""

from __future__ import annotations

from datetime import UTC, datetime

import numpy as np
import pytest

from models.depth_grid import DEPTH_GRID_SHAPE
from models.frames import FrameState
from service import queries
from service.store.frames import encode_depth_grid
from worker.jobs.graph_updates import IdPool, attach_segment

P = {"x": 0.0, "y": 0.0, "z": 2.0}
Q = {"x": 0.5, "y": 0.0, "z": 2.0}
INTRINSICS = {"fx": 525.0, "fy": 525.0, "cx": 320.0, "cy": 240.0, "width": 640, "height": 480}
T = 1.8e9  # stamps are T + seconds
POSE = {"position": {"x": 0.0, "y": 0.0, "z": 0.0},
        "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}}  # fmt: skip


def _cell(p: dict[str, float]) -> tuple[int, int]:
    rows, cols = DEPTH_GRID_SHAPE
    u = INTRINSICS["fx"] * p["x"] / p["z"] + INTRINSICS["cx"]
    v = INTRINSICS["fy"] * p["y"] / p["z"] + INTRINSICS["cy"]
    return int(v / 480 * rows), int(u / 640 * cols)


def _frame(api, fid: str, stamp: float, standing: list[dict[str, float]]) -> None:
    grid = np.full(DEPTH_GRID_SHAPE, 2500, np.uint16)
    for p in standing:
        r, c = _cell(p)
        grid[r - 2 : r + 3, c - 2 : c + 3] = 1950
    api.ctx.store.frames._col.insert_one({
        "_id": fid, "map_id": "m", "robot_id": "r", "stamp": T + stamp, "pose": POSE,
        "intrinsics": INTRINSICS, "state": FrameState.PROCESSED.value,
        "depth_grid": encode_depth_grid(grid),
    })  # fmt: skip


def _seen(api, fid: str, stamp: float, index: int, at: dict[str, float], **kw) -> int:
    """A segment of frame ``fid`` at ``at`` attached to the graph; its instance id."""
    store = api.ctx.store
    sid = f"{fid}:{index}"
    store.segments.upsert_many([{
        "_id": sid, "map_id": "m", "frame_id": fid, "stamp": T + stamp, "index": index,
        "plane_id": 1, "pixel_box": [0, 0, 1, 1], "pixel_count": 1,
        "mask": {"box": [0, 0, 1, 1], "counts": [0, 1]}, "centroid": at,
        "aabb_min": at, "aabb_max": at,
        "dims": {"height": 0.1, "width": 0.1, "depth": 0.1, "volume": 0.0, "yaw_deg": 0.0},
        "view_depth_m": 2.0, "voxel_count": 1, "hull": [[0, 0], [1, 0], [0, 1]], "cells": [],
    }])  # fmt: skip
    sighting = {"stamp": T + stamp, "map_id": "m", "position": at, "plane_id": 1,
                "frame_id": fid, "segment_id": sid}  # fmt: skip
    got = attach_segment(
        store, map_id="m", segment_id=sid, sighting=sighting,
        instance_neighbours=set(kw.get("instances", ())),
        class_neighbours=set(kw.get("classes", ())),
        instance_ids=IdPool(store, "instance", 1), class_ids=IdPool(store, "class", 1),
    )  # fmt: skip
    return got.instance_id


def _changes(api, start: float, end: float) -> list[tuple]:
    iso = [datetime.fromtimestamp(T + t, UTC).isoformat() for t in (start, end)]
    r = api.http.get("/v1/maps/m/changes", headers=api.headers("operator"),
                     params={"from": iso[0], "to": iso[1], "method": "graph"})  # fmt: skip
    assert r.status_code == 200, r.text
    return sorted(
        (c["kind"], c["instance_id"], c["new_instance_id"]) for c in r.json()["data"]
    )  # fmt: skip


def _map(api) -> None:
    r = api.http.put("/v1/maps/m/settings", headers=api.headers("admin"), json={})
    assert r.status_code == 200, r.text


@pytest.mark.parametrize("one_by_one", [100, 0])  # the look back asked per instance, at once
def test_an_object_brought_back_to_its_old_place_appeared_again(api, monkeypatch, one_by_one):
    monkeypatch.setattr(queries, "RETURNED_ONE_BY_ONE", one_by_one)
    _map(api)
    _frame(api, "f1", 100.0, [P])
    a = _seen(api, "f1", 100.0, 0, P)
    _seen(api, "f1", 150.0, 1, P, instances=[a])  # two sightings: not noise
    _frame(api, "f2", 1100.0, [])  # window 1: P seen empty
    _frame(api, "f3", 2100.0, [P])  # window 2: back at P, the old instance taken up
    assert _seen(api, "f3", 2100.0, 0, P, instances=[a]) == a
    assert _changes(api, 1000.0, 2000.0) == [("disappeared", a, None)]
    assert _changes(api, 2000.0, 3000.0) == [("appeared", a, None)]


@pytest.mark.parametrize("one_by_one", [100, 0])
def test_brought_back_while_another_of_its_class_went_is_a_move(api, monkeypatch, one_by_one):
    monkeypatch.setattr(queries, "RETURNED_ONE_BY_ONE", one_by_one)
    _map(api)
    _frame(api, "f1", 100.0, [P, Q])
    a = _seen(api, "f1", 100.0, 0, P)
    _seen(api, "f1", 150.0, 2, P, instances=[a])
    cls = api.ctx.store.instances.get(a).class_id
    b = _seen(api, "f1", 100.0, 1, Q, classes=[cls])  # another object of the class
    _frame(api, "f2", 1100.0, [Q])  # window 1: A gone from P, B still at Q
    _seen(api, "f2", 1100.0, 0, Q, instances=[b])
    _frame(api, "f3", 2100.0, [P])  # window 2: B gone from Q, one of the class back at P
    _seen(api, "f3", 2100.0, 0, P, instances=[a])
    assert _changes(api, 1000.0, 2000.0) == [("disappeared", a, None)]
    assert _changes(api, 2000.0, 3000.0) == [("moved", b, a)]


def test_seen_in_the_window_before_is_not_new(api):
    """Seen in each window: nothing appeared, though it was seen before the window."""
    _map(api)
    _frame(api, "f0", 100.0, [P])
    a = _seen(api, "f0", 100.0, 0, P)
    for k, stamp in enumerate((1100.0, 2100.0), start=1):
        _frame(api, f"f{k}", stamp, [P])
        assert _seen(api, f"f{k}", stamp, 0, P, instances=[a]) == a
    assert _changes(api, 1000.0, 2000.0) == []
    assert _changes(api, 2000.0, 3000.0) == []


def test_one_segment_is_no_appearance_on_its_own(api):
    _map(api)
    _frame(api, "f1", 1100.0, [])  # window 1: P seen empty
    _frame(api, "f2", 2100.0, [P])  # window 2: something new at P, segmented once
    new = _seen(api, "f2", 2100.0, 0, P)
    assert _changes(api, 2000.0, 3000.0) == []
    _seen(api, "f2", 2150.0, 1, P, instances=[new])  # ... and again: it appeared
    assert _changes(api, 2000.0, 3000.0) == [("appeared", new, None)]


def test_one_segment_pairs_into_a_move(api):
    _map(api)
    _frame(api, "f1", 100.0, [Q])
    b = _seen(api, "f1", 100.0, 0, Q)
    _seen(api, "f1", 150.0, 1, Q, instances=[b])
    cls = api.ctx.store.instances.get(b).class_id
    _frame(api, "f2", 1100.0, [Q])  # window 1: P seen empty, B still at Q
    _seen(api, "f2", 1100.0, 0, Q, instances=[b])
    _frame(api, "f3", 2100.0, [P])  # window 2: Q empty, one of B's class at P, once
    new = _seen(api, "f3", 2100.0, 0, P, classes=[cls])
    assert _changes(api, 2000.0, 3000.0) == [("moved", b, new)]


def test_seen_again_where_nobody_looked_meanwhile_is_not_brought_back(api):
    """No frame of the window before saw P: A was not seen there, not seen gone; another
    of its class gone from Q is a disappearance, not A's move."""
    _map(api)
    _frame(api, "f1", 100.0, [P, Q])
    a = _seen(api, "f1", 100.0, 0, P)
    _seen(api, "f1", 150.0, 2, P, instances=[a])
    cls = api.ctx.store.instances.get(a).class_id
    b = _seen(api, "f1", 100.0, 1, Q, classes=[cls])
    _seen(api, "f1", 150.0, 3, Q, instances=[b])
    _frame(api, "f3", 2100.0, [P])  # window 2 (nothing in window 1): Q empty, A at P
    _seen(api, "f3", 2100.0, 0, P, instances=[a])
    assert _changes(api, 2000.0, 3000.0) == [("disappeared", b, None)]
