"""Segments: binary masks and hulls, the last segment of many instances before a time."""

from __future__ import annotations

import numpy as np
import pytest


def test_segment_masks_and_hulls_are_stored_as_binary_and_old_lists_still_read(store, db):
    from service.store.segments import pack_hull, pack_mask, unpack_mask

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
        assert doc.rle() == rle  # the repository's model decodes both forms
        assert doc.hull.dtype == np.float64 and np.array_equal(doc.hull, hull)
        assert unpack_mask(doc.mask) == rle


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
        assert {k: v.id for k, v in got.items()} == expected, before
        for iid, doc in got.items():
            one = store.segments.last_before(iid, before)
            assert one is not None and one.stamp == doc.stamp
