"""The feature map's cells and events: exact arrays back, cells by place, events by time and
by cluster."""

from __future__ import annotations

from datetime import UTC, datetime

import numpy as np
import pymongo
import pytest

from models.common import Vec3
from models.world import FeatureEvent, FeatureSegment, MaskRle
from service.store.features import FeatureCell, cell_of

NOW = datetime(2026, 12, 22, 9, 0, tzinfo=UTC)


def _cell(cell, points, updated) -> FeatureCell:
    n = len(points)
    return FeatureCell(
        cell,
        {
            "ids": np.arange(1, n + 1, dtype=np.int64),
            "points": np.asarray(points, dtype=np.float64),
            "descriptors": np.arange(n * 2 * 32, dtype=np.int64).astype(np.uint8).reshape(n, 2, 32),
            "updated": np.asarray(updated, dtype=np.float64),
            "frames": np.array([[0, -1]] * n, dtype=np.int64),
        },
        ["frame-a"],
    )


def _needs_bulk(db) -> None:
    if not isinstance(db, pymongo.database.Database):
        pytest.skip("mongomock's bulk_write does not take this pymongo's UpdateOne")


def test_cells_round_trip_exactly_and_an_emptied_cell_goes(store, db):
    _needs_bulk(db)
    a = _cell((0, 0), [[0.1, 0.2, 0.7], [0.5, 0.5, 0.9]], [10.0, 20.0])
    b = _cell((1, 0), [[1.2, 0.1, 0.8]], [30.0])
    store.feature_cells.save("m", [a, b], NOW)
    got = {c.cell: c for c in store.feature_cells.load("m", [(0, 0), (1, 0), (5, 5)])}
    assert set(got) == {(0, 0), (1, 0)}
    for name, array in a.arrays.items():
        assert got[(0, 0)].arrays[name].dtype == array.dtype
        np.testing.assert_array_equal(got[(0, 0)].arrays[name], array)
    assert got[(0, 0)].frame_ids == ["frame-a"]
    assert store.feature_cells.sizes("m") == (2, 3)
    assert store.feature_cells.load("other", [(0, 0)]) == []
    store.feature_cells.save("m", [FeatureCell((1, 0))], NOW)
    assert [c.cell for c in store.feature_cells.load("m", [(0, 0), (1, 0)])] == [(0, 0)]


def test_cells_are_found_by_place() -> None:
    assert cell_of(2.5, 3.5) == (2, 3) and cell_of(-0.1, 0.0) == (-1, 0)


def _event(event_id: str, noticed: float, clusters: list[int]) -> FeatureEvent:
    seg = FeatureSegment(
        frame_id="f1", stamp=datetime.fromtimestamp(noticed - 100, UTC), box=(1, 2, 5, 6),
        mask=MaskRle(box=[1, 2, 5, 6], counts=[0, 16]), pixels=16,
        centroid=Vec3(x=1.0, y=2.0, z=0.8), clusters=3, instance_id=4,
    )  # fmt: skip
    return FeatureEvent.model_validate({
        "_id": event_id, "map_id": "m", "kind": "disappeared",
        "noticed_at": datetime.fromtimestamp(noticed, UTC), "noticed_frame": "f9",
        "last_seen": seg.stamp, "position": Vec3(x=1.0, y=2.0, z=0.8), "clusters": clusters,
        "segments": [seg], "instance_id": 4,
    })  # fmt: skip


def test_events_by_time_and_by_cluster(store):
    t = NOW.timestamp()
    store.feature_events.save(_event("m:1", t, [1, 2, 3]))
    store.feature_events.save(_event("m:7", t + 60, [7, 8, 9]))
    got = store.feature_events.between("m", t, t + 60)
    assert [e.id for e in got] == ["m:1"]
    assert got[0] == _event("m:1", t, [1, 2, 3])  # exactly what was saved
    assert [e.id for e in store.feature_events.holding("m", [9, 42])] == ["m:7"]
    assert store.feature_events.holding("m", []) == []
    store.feature_events.save(_event("m:1", t, [1, 2, 3, 4]))  # saved again: replaced
    assert store.feature_events.holding("m", [4])[0].clusters == [1, 2, 3, 4]
    store.feature_events.delete(["m:1"])
    assert [e.id for e in store.feature_events.holding("m", [1, 2, 3, 7])] == ["m:7"]
    assert got[0].to_public().event_id == "m:1"


def test_events_by_the_frames_they_cut_from(store):
    t = NOW.timestamp()
    store.feature_events.save(_event("m:1", t, [1, 2, 3]))  # a segment in f1
    assert [e.id for e in store.feature_events.seen_in("m", ["f0", "f1"])] == ["m:1"]
    assert store.feature_events.seen_in("m", ["f2"]) == []
    assert store.feature_events.seen_in("m", ["f1"], kind="appeared") == []
    assert store.feature_events.seen_in("other", ["f1"]) == []
    assert store.feature_events.seen_in("m", []) == []
