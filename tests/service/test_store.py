"""Repositories on every backend (mongomock, embedded server, real MongoDB if configured)."""

from __future__ import annotations

from datetime import UTC, datetime, timedelta

import numpy as np
import pymongo
import pytest

from migrations.runner import apply_all
from models.common import Intrinsics, Pose, Quaternion, Vec3
from models.frames import FrameDoc, FrameState, FrameSummary, ImageInfo
from models.keys import Role
from service.errors import AlreadyExists, NotFound
from service.store import Store
from service.store import blobs as blobs_module


@pytest.fixture
def store(db):
    apply_all(db)
    return Store(db)


def frame_doc(frame_id: str = "f1", **over) -> FrameDoc:
    image = ImageInfo(format="png", bytes=10, sha256="0" * 64, width=64, height=48)
    data = dict(
        _id=frame_id,
        robot_id="r1",
        map_id="m1",
        stamp=datetime(2026, 12, 14, 10, 31, 7, 250000, tzinfo=UTC),
        received_at=datetime(2026, 12, 14, 10, 31, 8, tzinfo=UTC),
        intrinsics=Intrinsics(fx=50, fy=50, cx=31.5, cy=23.5, width=64, height=48),
        depth_scale=1000.0,
        pose=Pose(position=Vec3(x=1, y=2, z=3), orientation=Quaternion(x=0, y=0, z=0, w=1)),
        color=image,
        depth=image,
        color_blob="b_1",
        depth_blob="b_2",
        content_hash="abc",
        job_id="j_1",
        state=FrameState.QUEUED,
    )
    data.update(over)
    return FrameDoc(**data)


def test_frame_round_trip_keeps_exact_times(store):
    doc = frame_doc()
    store.frames.insert(doc)
    got = store.frames.get("f1")
    assert got == doc
    assert got.stamp == datetime(2026, 12, 14, 10, 31, 7, 250000, tzinfo=UTC)


def test_frame_duplicate_id_raises(store):
    store.frames.insert(frame_doc())
    with pytest.raises(AlreadyExists):
        store.frames.insert(frame_doc())


def test_frame_state_transitions(store):
    store.frames.insert(frame_doc())
    assert store.frames.set_state("f1", FrameState.PROCESSING, only_from=FrameState.QUEUED)
    assert not store.frames.set_state("f1", FrameState.PROCESSING, only_from=FrameState.QUEUED)
    summary = FrameSummary(
        point_count=7, bbox_min=Vec3(x=0, y=0, z=0), bbox_max=Vec3(x=1, y=1, z=1)
    )
    store.frames.mark_processed("f1", summary)
    got = store.frames.get("f1")
    assert got.state == FrameState.PROCESSED and got.summary == summary
    assert got.processed_at is not None
    store.frames.mark_failed("f1", "boom")
    assert store.frames.get("f1").error == "boom"
    assert store.frames.count_by_state() == {"failed": 1}


def test_frames_queued_before_and_paging(store):
    old = datetime.now(UTC) - timedelta(minutes=5)
    for i in range(5):
        store.frames.insert(frame_doc(f"f{i}", received_at=old, job_id=f"j{i}"))
    store.frames.set_state("f2", FrameState.PROCESSED)
    waiting = store.frames.queued_job_ids(received_before=datetime.now(UTC) - timedelta(seconds=30))
    assert waiting == {"j0": "f0", "j1": "f1", "j3": "f3", "j4": "f4"}
    assert store.frames.queued_job_ids(received_before=old - timedelta(seconds=1)) == {}
    first = store.frames.page(limit=2)
    second = store.frames.page(limit=2, after=first[-1].id)
    assert [f.id for f in first + second] == ["f0", "f1", "f2", "f3"]
    assert [f.id for f in store.frames.page(state=FrameState.PROCESSED)] == ["f2"]


def test_blobs_inline_and_gridfs(store, db, monkeypatch):
    small = bytes(range(256)) * 10
    blob = store.blobs.put(small, content_type="image/png")
    assert blob.startswith("b_") and store.blobs.get(blob) == small
    store.blobs.delete(blob)
    missing_ids = [blob]
    if isinstance(db, pymongo.database.Database):  # GridFS needs a real client, not mongomock
        monkeypatch.setattr(blobs_module, "INLINE_MAX_BYTES", 100)
        big = b"\x00\xff" * 5000
        gblob = store.blobs.put(big, content_type="application/octet-stream")
        assert gblob.startswith("g_") and store.blobs.get(gblob) == big
        store.blobs.delete(gblob)
        missing_ids += [gblob, "g_notanid"]
    for missing in missing_ids:
        with pytest.raises(NotFound):
            store.blobs.get(missing)


def test_keys_are_hashed_and_revocable(store, db):
    plaintext, doc = store.keys.create(Role.ROBOT, name="r", robot_id="r1")
    raw = db["api_keys"].find_one({"_id": doc.id})
    assert plaintext not in str(raw)
    assert store.keys.lookup(plaintext).role == Role.ROBOT
    assert store.keys.lookup("ow_wrong") is None
    assert store.keys.revoke(doc.id) and not store.keys.revoke(doc.id)
    assert store.keys.lookup(plaintext).revoked_at is not None
    admin = store.keys.ensure("a-long-bootstrap-secret", Role.ADMIN, name="b", key_id="k_b")
    again = store.keys.ensure("a-long-bootstrap-secret", Role.ADMIN, name="b", key_id="k_b")
    assert admin.id == again.id == "k_b" and len(store.keys.list_all()) == 2


def test_counters_are_sequential(store):
    assert [store.counters.next("class") for _ in range(3)] == [1, 2, 3]
    assert store.counters.next("class", n=5) == 4
    assert store.counters.current("class") == 8
    assert store.counters.next("instance") == 1


def test_stats_histogram(store):
    for value in (0.01, 0.2, 0.2, 3.0, 1000.0):
        store.stats.observe("lat", value)
    rows, count, total = store.stats.histogram("lat")
    buckets = dict(rows)
    assert count == 5 and total == pytest.approx(1003.41)
    assert buckets[0.05] == 1 and buckets[0.25] == 3 and buckets[5.0] == 4
    assert buckets[float("inf")] == 5


def test_registry(store):
    store.registry.touch_robot("r2")
    store.registry.touch_robot("r1")
    store.registry.touch_robot("r1")
    store.maps.touch("m")
    assert store.registry.robot_ids() == ["r1", "r2"] and store.maps.ids() == ["m"]


def test_shape_index_entries_keep_their_shape_and_old_bare_ids_still_read(store, db):
    from service.store.shapes import SEGMENTS_PER_BUCKET, ShapeEntry, bucket

    if not isinstance(db, pymongo.database.Database):
        pytest.skip("mongomock's bulk_write does not take this pymongo's UpdateOne")
    dims = (0.12, 0.12, 0.12)
    entries = {
        f"f{i}:0": ShapeEntry(f"f{i}:0", dims, 1.25 + i / 100, 1_793_610_000.5 + i)
        for i in range(SEGMENTS_PER_BUCKET + 2)
    }
    store.shapes.add("m1", entries)
    key = "m1|" + "|".join(str(v) for v in bucket(dims))
    db["shape_index"].update_one({"_id": key}, {"$push": {"segs": "old:3"}})  # a bare id
    far = (0.5, 0.5, 0.5)
    near, nothing = store.shapes.lookup("m1", [dims, far], 0.84)
    assert nothing == []
    # the newest SEGMENTS_PER_BUCKET are kept, each with its dimensions, depth and stamp
    assert near[-1] == ShapeEntry("old:3")
    kept = near[:-1]
    assert [e.segment_id for e in kept] == [f"f{i}:0" for i in range(2, SEGMENTS_PER_BUCKET + 2)]
    for e in kept:
        want = entries[e.segment_id]
        assert e == want  # exactly: the entry's test must be the document's


def test_depth_grid_round_trip():
    from service.store.frames import decode_depth_grid, encode_depth_grid

    grid = (np.arange(30 * 40, dtype=np.uint16) * 7).reshape(30, 40)
    stored = encode_depth_grid(grid)
    assert stored["shape"] == [30, 40] and len(stored["mm"]) < grid.nbytes
    back = decode_depth_grid(stored)
    assert back is not None and back.dtype == np.uint16 and (back == grid).all()
    assert decode_depth_grid(None) is None


def test_segment_masks_and_hulls_are_stored_as_binary_and_old_lists_still_read(store, db):
    from service.store.segments import pack_hull, pack_mask, unpack_hull, unpack_mask

    rle = {"box": [3, 4, 9, 7], "counts": [0, 5, 2, 11]}
    hull = np.array([[1.25, 2.0], [1.5, 2.0], [1.5, 2.375]])
    db["segments"].insert_many(
        [
            {"_id": "new:0", "mask": pack_mask(rle), "hull": pack_hull(hull)},
            {"_id": "old:0", "mask": rle, "hull": hull.tolist()},  # written before binary
        ]
    )
    stored = db["segments"].find_one({"_id": "new:0"})
    assert isinstance(stored["mask"]["counts"], bytes) and isinstance(stored["hull"], bytes)
    for doc in store.segments.many(["new:0", "old:0"], ("hull",)):
        assert unpack_mask(doc["mask"]) == rle
        got = unpack_hull(doc["hull"])
        assert got.dtype == np.float64 and np.array_equal(got, hull)


def test_icp_cache_reads_and_writes_many_pairs_at_once_and_the_first_writer_wins(store, db):
    from service.store.icp_cache import entry

    if not isinstance(db, pymongo.database.Database):
        pytest.skip("mongomock's bulk_write does not take this pymongo's UpdateOne")
    eye = np.eye(4).reshape(-1).tolist()
    shifted = np.eye(4)
    shifted[0, 3] = 0.02
    made = [
        entry("f3", "f1", "p", transform=shifted.reshape(-1).tolist(), fitness=0.9,
              rmse=0.004, accepted=True, seconds=0.01),
        entry("f3", "f2", "p", transform=eye, fitness=0.1, rmse=0.02, accepted=False,
              seconds=0.01),
    ]  # fmt: skip
    store.icp_cache.put_many(made)
    store.icp_cache.put_many([])  # nothing to write is not an error
    # a second writer of the same pair changes nothing
    store.icp_cache.put_many([{**made[0], "fitness": 0.5}])
    got = store.icp_cache.get_many("f3", ["f1", "f2", "f9"], "p")
    assert sorted(got) == ["f1", "f2"]
    assert got["f1"]["fitness"] == 0.9 and got["f1"]["accepted"] == 1
    assert got["f1"]["transform"][3] == pytest.approx(0.02)
    assert got["f2"]["accepted"] == 0
    # the pair is unordered, the parameters are not
    assert store.icp_cache.get("f1", "f3", "p")["source"] == "f3"
    assert store.icp_cache.get_many("f3", ["f1"], "q") == {}
    assert store.icp_cache.get_many("f3", [], "p") == {}
    assert store.icp_cache.count() == 2


def _sighting_segments(db, rows):
    """Segments of (id, instance, stamp) in map m1, and one of another instance in map m2 at
    each stamp (an instance is of one map)."""
    docs = []
    for sid, iid, stamp in rows:
        base = {"stamp": stamp, "frame_id": f"f{stamp}", "centroid": {"x": 0, "y": 0, "z": 0},
                "plane_id": 1, "class_id": 1}  # fmt: skip
        docs.append({"_id": sid, "map_id": "m1", "instance_id": iid, **base})
        docs.append({"_id": f"other-{sid}", "map_id": "m2", "instance_id": iid + 100, **base})
    db["segments"].insert_many(docs)


@pytest.mark.parametrize("batch", [None, 2, 3])
def test_last_before_each_is_last_before_for_every_instance(store, db, batch):
    """Pages of any size, stamps shared across a page's end, an instance seen only long
    before (found by its own query), one never seen before the time, another map ignored."""
    rows = [("a1", 1, 10.0), ("b1", 2, 10.0), ("c1", 3, 11.0), ("a2", 1, 12.0),
            ("b2", 2, 12.0), ("c2", 3, 12.0), ("d1", 4, 1.0), ("a3", 1, 20.0),
            ("e1", 5, 19.0)]  # fmt: skip
    _sighting_segments(db, rows)
    wanted = {1, 2, 3, 4, 5, 6}
    for before in (0.5, 10.0, 11.5, 12.0, 19.5, 30.0):
        got = store.segments.last_before_each("m1", wanted, before, batch=batch)
        expected = {}
        for iid in wanted:
            mine = [r for r in rows if r[1] == iid and r[2] <= before]
            if mine:
                expected[iid] = max(mine, key=lambda r: r[2])[0]
        assert {k: v["_id"] for k, v in got.items()} == expected, before
        for iid, doc in got.items():
            one = store.segments.last_before(iid, before)
            assert one is not None and one["stamp"] == doc["stamp"]


@pytest.mark.parametrize("page", [2, 3, 256])
def test_views_newest_first_in_pages_with_shared_stamps(store, page):
    """Every processed frame of the map in [start, end] once, newest first, whatever the
    page size: stamps shared across a page's end, a whole page at one stamp, other maps
    and unprocessed frames among them."""
    base = datetime(2026, 12, 14, 10, 0, 0, tzinfo=UTC)
    rows = [("a", 0, "m1"), ("b", 1, "m1"), ("c", 1, "m1"), ("d", 1, "m1"), ("e", 1, "m2"),
            ("f", 2, "m1"), ("g", 3, "m1"), ("h", 3, "m1"), ("q", 3, "m1"), ("z", 9, "m1")]
    for fid, sec, m in rows:
        store.frames.insert(frame_doc(fid, map_id=m, stamp=base + timedelta(seconds=sec),
                                      state=FrameState.PROCESSED))  # fmt: skip
    store.frames.insert(frame_doc("u", stamp=base + timedelta(seconds=2)))  # queued
    t = base.timestamp()
    got = [(v["_id"], v["stamp"] - t) for v in store.frames.views("m1", t + 1, t + 3, page=page)]
    assert sorted(i for i, _ in got) == ["b", "c", "d", "f", "g", "h", "q"]  # each once
    assert [s for _, s in got] == sorted((s for _, s in got), reverse=True)
    views = store.frames.views("m1", t, t + 9, page=page)
    assert next(views)["_id"] == "z"  # read lazily: the first page answers the first frame
