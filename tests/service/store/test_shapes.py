"""The shape index."""

from __future__ import annotations

import pymongo
import pytest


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
