"""Activation of a clustering version on the real (embedded) database: readers during an
activation see the old graph or the new one, never a mix; the incremental worker waits
while an activation runs."""

from __future__ import annotations

import threading

import pytest

from models.world import MapSettings
from service.store import Store
from service.store.clusterings import Assignment
from service.store.locks import LockTimeout
from worker.jobs import activate as activation
from worker.jobs import process_frame

N_SEGMENTS = 1500


def fill(store: Store) -> tuple[list[str], list[int]]:
    """N segments of map m, instance k // 2 (ids from 1), one class per instance."""
    store.maps.put_settings("m", MapSettings())
    ids = [f"f{k // 10}:{k % 10}" for k in range(N_SEGMENTS)]
    inst = [k // 2 + 1 for k in range(N_SEGMENTS)]
    docs = []
    for k, (sid, iid) in enumerate(zip(ids, inst, strict=True)):
        docs.append({"_id": sid, "map_id": "m", "frame_id": sid.split(":")[0], "stamp": float(k),
                     "centroid": {"x": 0.01 * k, "y": 0.0, "z": 0.75}, "plane_id": 1,
                     "instance_id": iid, "class_id": iid, "instance_id_1": 0, "class_id_1": 0,
                     "pixel_count": 100, "dims": {"height": 0.05 + 0.001 * k}, "view_depth_m": 1.0,
                     "top_hidden": k == 1})  # fmt: skip
    store.db["segments"].insert_many(docs)
    for iid in sorted(set(inst)):
        seen = {"stamp": 0.0, "map_id": "m", "position": {"x": 0, "y": 0, "z": 0},
                "plane_id": 1, "frame_id": "f", "segment_id": "s", "instance_id": iid}  # fmt: skip
        store.instances.create(iid, seen, map_id="m", class_id=iid)
        store.classes.create(iid, seen)
    store.counters.next("instance", max(inst))
    store.counters.next("class", max(inst))
    return ids, inst


def snapshot(store: Store) -> tuple[int, ...]:
    """One reader's view: every segment's instance id, in one request's slot."""
    view = store.current()
    return tuple(d.instance_id for d in view.segments.for_map("m", ("instance_id",)))


def test_readers_see_the_old_or_the_new_graph_never_a_mix(wire_db):
    store = Store(wire_db)
    ids, inst = fill(store)
    # the new version merges instances pairwise: 1+2, 3+4, ...
    merged = [(i + 1) // 2 for i in inst]
    cid = store.clusterings.create(map_id="m", algorithm="graph", params={}, state="ready",
                                   input={}, metrics={}, diff={})  # fmt: skip
    store.clusterings.save_assignment(cid, Assignment(ids, merged, merged), field="assignment_blob")
    old = snapshot(store)
    seen: list[tuple[int, ...]] = []
    stop = threading.Event()

    def reader() -> None:
        reader_store = Store(wire_db)
        while not stop.is_set():
            seen.append(snapshot(reader_store))

    threads = [threading.Thread(target=reader) for _ in range(2)]
    for t in threads:
        t.start()
    try:
        result = activation.activate(store, cid, owner="test")
    finally:
        stop.set()
        for t in threads:
            t.join()
    new = snapshot(store)
    assert new != old
    assert len(set(new)) == len(set(old)) // 2 + len(set(old)) % 2
    assert result["segments_written"] == N_SEGMENTS
    assert len(seen) >= 5
    assert {s for s in seen} <= {old, new}  # each read saw one whole version
    # the merge kept the older id of each pair, the other is an alias
    view = store.current()
    assert view.instances.resolve(2) == (1, view.instances.get(1))
    assert view.instances.get(1).sightings == 4
    # ... and the heights its views agree on come from its segments whose top was seen, in
    # time order, as the worker keeps them (segment 1's top was hidden)
    heights = view.instances.get(1).height_views
    assert [h for h, _ in heights] == pytest.approx([0.050, 0.052, 0.053])
    assert [d for _, d in heights] == [1.0, 1.0, 1.0]


def test_incremental_association_waits_for_a_running_activation(wire_db, monkeypatch):
    store = Store(wire_db)
    assert store.graph.begin_activation("activator", ttl_s=60)
    monkeypatch.setattr(process_frame, "ACTIVATION_WAIT_S", 0.6)
    monkeypatch.setattr(process_frame, "ACTIVATION_POLL_S", 0.1)
    with pytest.raises(LockTimeout):
        with process_frame.graph_lock(store, "map:m", "worker"):
            pytest.fail("attached segments while an activation ran")
    assert store.locks.try_acquire("map:m", "someone-else", ttl_s=5)  # it let the lock go
    store.locks.release("map:m", "someone-else")
    assert not store.graph.begin_activation("second", ttl_s=60)  # one activation at a time
    store.graph.end_activation("activator")
    with process_frame.graph_lock(store, "map:m", "worker") as graph:
        assert graph.slot == 0
