"""Merges keep the older id; the other becomes an alias that queries resolve and say so."""

from __future__ import annotations

from worker.jobs.graph_updates import GraphWrites, IdPool, attach_segment


def _segment(api, sid, stamp):
    api.ctx.store.segments.upsert_many(
        [
            {
                "_id": sid,
                "map_id": "m",
                "frame_id": sid.split(":")[0],
                "stamp": stamp,
                "index": 0,
                "plane_id": 1,
                "pixel_box": [0, 0, 1, 1],
                "pixel_count": 1,
                "mask": {"box": [0, 0, 1, 1], "counts": [0, 1]},
                "centroid": {"x": 1.0, "y": 2.0, "z": 0.8},
                "aabb_min": {"x": 1, "y": 2, "z": 0.75},
                "aabb_max": {"x": 1, "y": 2, "z": 0.85},
                "dims": {"height": 0.1, "width": 0.1, "depth": 0.1, "volume": 0.0, "yaw_deg": 0.0},
                "view_depth_m": 1.0,
                "voxel_count": 1,
                "hull": [[0, 0], [1, 0], [0, 1]],
                "cells": [],
            }
        ]
    )


def _attach(api, sid, stamp, instances=(), classes=(), writes=None):
    _segment(api, sid, stamp)
    store = api.ctx.store
    sighting = {
        "stamp": stamp,
        "map_id": "m",
        "position": {"x": 1.0, "y": 2.0, "z": 0.8},
        "plane_id": 1,
        "frame_id": sid.split(":")[0],
        "segment_id": sid,
    }
    return attach_segment(
        store,
        map_id="m",
        segment_id=sid,
        sighting=sighting,
        instance_neighbours=set(instances),
        class_neighbours=set(classes),
        instance_ids=IdPool(store, "instance", 1),
        class_ids=IdPool(store, "class", 1),
        writes=writes,
    )


def test_class_merge_keeps_the_older_id_and_the_alias_resolves(api):
    a = _attach(api, "f1:0", 100.0)
    b = _attach(api, "f2:0", 200.0)
    assert (a.instance_id, a.class_id, b.instance_id, b.class_id) == (1, 1, 2, 2)
    c = _attach(api, "f3:0", 300.0, classes=[2, 1])  # looks like both: the classes merge
    assert c.class_id == 1 and c.merged_classes == [2] and c.new_instance
    op = api.headers("operator")
    merged = api.http.get("/v1/classes/2", headers=op).json()
    assert merged["class_id"] == 1 and merged["resolved_from"] == 2
    assert sorted(merged["instance_ids"]) == [1, 2, 3] and merged["aliases"] == [2]
    assert merged["sightings"] == 3
    seen = api.http.get("/v1/classes/2/last-seen", headers=op).json()
    assert seen["class_id"] == 1 and seen["resolved_from"] == 2 and seen["segment_id"] == "f3:0"
    assert api.http.get("/v1/classes/2/history", headers=op).json()["count"] == 3
    assert [k["class_id"] for k in api.http.get("/v1/classes", headers=op).json()["data"]] == [1]
    segment = api.http.get("/v1/segments/f2:0", headers=op).json()
    assert segment["class_id"] == 1 and segment["instance_id"] == 2


def test_instance_merge_keeps_the_older_id_and_merges_their_classes(api):
    _attach(api, "f1:0", 100.0)  # instance 1, class 1
    _attach(api, "f2:0", 200.0)  # instance 2, class 2
    bridge = _attach(api, "f3:0", 150.0, instances=[2, 1])
    assert bridge.instance_id == 1 and bridge.merged_instances == [2]
    assert bridge.class_id == 1 and bridge.merged_classes == [2]
    op = api.headers("operator")
    inst = api.http.get("/v1/instances/2", headers=op).json()
    assert inst["instance_id"] == 1 and inst["resolved_from"] == 2 and inst["sightings"] == 3
    assert inst["first_seen"]["segment_id"] == "f1:0"
    assert inst["last_seen"]["segment_id"] == "f2:0"  # the latest sighting (stamp 200)
    history = api.http.get("/v1/instances/1/history", headers=op).json()["data"]
    assert [h["segment_id"] for h in history] == ["f1:0", "f3:0", "f2:0"]
    # a later merge into the survivor flattens aliases: 2 -> 1 stays one hop
    _attach(api, "f4:0", 400.0)  # instance 3
    _attach(api, "f5:0", 500.0, instances=[3, 2])  # 2 resolves to 1
    assert api.http.get("/v1/instances/3", headers=op).json()["instance_id"] == 1
    assert api.ctx.store.instances.aliases(1) == [2, 3]


def test_a_frames_graph_writes_wait_for_the_flush_and_its_reads_see_them(api):
    store = api.ctx.store
    writes = GraphWrites(store)
    a = _attach(api, "f1:0", 100.0, writes=writes)
    assert store.instances.get(a.instance_id) is None  # not written yet ...
    # ... but the frame's next segment joins it as if it were
    b = _attach(api, "f1:1", 150.0, instances=[a.instance_id], writes=writes)
    assert (b.instance_id, b.class_id, b.new_instance) == (a.instance_id, a.class_id, False)
    assert store.segments.get("f1:0").instance_id == 0
    writes.flush()
    inst = store.instances.get(a.instance_id)
    assert inst.sightings == 2 and inst.last_seen["segment_id"] == "f1:1"
    assert store.classes.get(a.class_id).sightings == 2
    assert store.segments.get("f1:0").instance_id == a.instance_id
    assert store.segments.get("f1:1").class_id == a.class_id
    # a merge goes to the database at once, after what was pending
    c = _attach(api, "f2:0", 200.0, writes=writes)  # a new instance and class, pending
    d = _attach(api, "f2:1", 50.0, instances=[c.instance_id, a.instance_id], writes=writes)
    assert d.instance_id == a.instance_id and d.merged_instances == [c.instance_id]
    assert store.segments.get("f2:0").instance_id == a.instance_id  # reassigned
    writes.flush()
    inst = store.instances.get(a.instance_id)
    assert inst.sightings == 4
    assert inst.first_seen["segment_id"] == "f2:1"
    assert inst.last_seen["segment_id"] == "f2:0"
    assert store.instances.resolve(c.instance_id)[0] == a.instance_id
