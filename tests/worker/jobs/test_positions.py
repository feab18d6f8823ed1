"""Sightings placed from more of their object (``Associator._refine_positions``): a frame's
pieces of one instance make one sighting at their union, an earlier view the new one
overlapped takes the larger union's centre, moved into its own frame, and after a merge an
earlier frame's pieces of the merged instances share one position (``_place_merged``)."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from worker.descriptors import point_keys, voxel_centres
from worker.jobs.associate import Associator, _Placed
from worker.jobs.documents import Candidate


class _Graph:
    """What ``_refine_positions`` asks of ``GraphWrites``: merges resolved (7 into 5), and
    the position writes recorded."""

    def __init__(self) -> None:
        self.writes: list[tuple[str, dict[str, float], int, int, int]] = []

    def resolve(self, kind: str, obj_id: int):
        survivor = 5 if obj_id == 7 else obj_id
        return survivor, SimpleNamespace(class_id=50)

    def set_position(self, seg_id, position, voxels, instance_id, class_id) -> None:
        self.writes.append((seg_id, position, voxels, instance_id, class_id))


def _keys(x0: float, n: int) -> np.ndarray:
    """n voxels in a row along x from x0 (1 cm voxels), as sorted keys."""
    x = x0 + 0.01 * np.arange(n) + 0.005
    points = np.column_stack([x, np.full(n, 1.005), np.full(n, 0.505)])
    return np.unique(point_keys(points))


def _view(seg_id: str, frame_id: str, voxels: int | None) -> Candidate:
    return Candidate(
        id=seg_id, frame_id=frame_id, stamp=0.0, instance_id=5, class_id=50,
        hull=np.zeros((0, 2)), dims=(0.1, 0.1, 0.1), top_z=None, view_depth_m=1.0,
        pixels_per_metre=500.0, flatness=None, top_hidden=False, blobs={},
        position_voxels=voxels,
    )  # fmt: skip


def _associator(placed: list[_Placed], transforms: dict[str, np.ndarray]) -> Associator:
    a = Associator.__new__(Associator)  # only what _refine_positions reads
    a._placed = placed
    a._absorbed = {}
    a._graph = _Graph()  # type: ignore[assignment]
    a._transforms = transforms
    a.frame = SimpleNamespace(id="now")  # type: ignore[assignment]
    return a


def test_pieces_of_one_object_in_a_frame_share_one_sighting_at_their_union() -> None:
    left, right = _keys(1.0, 10), _keys(1.2, 30)  # cut in two by an occluder
    placed = [_Placed("now:0", left, [], 5, 50), _Placed("now:1", right, [], 7, 70)]
    a = _associator(placed, {})
    a._refine_positions()
    union = voxel_centres(np.unique(np.concatenate([left, right]))).mean(axis=0)
    assert [(w[0], w[2], w[3], w[4]) for w in a._graph.writes] == [
        ("now:0", 40, 5, 50), ("now:1", 40, 5, 50)
    ]  # fmt: skip
    for w in a._graph.writes:
        assert [w[1][k] for k in "xyz"] == pytest.approx(union.tolist())
    assert union[0] == pytest.approx((10 * 1.05 + 30 * 1.35) / 40)


def test_an_earlier_view_from_fewer_voxels_takes_the_union_moved_into_its_frame() -> None:
    """Only the views this one overlapped with fewer voxels behind their position, in
    other frames, and stored with the count; each moved by its frame's correction."""
    keys = _keys(1.0, 20)
    shift = np.eye(4)
    shift[0, 3] = 0.03  # this frame's points lie 3 cm further along x in frame "a"
    views = [
        _view("a:0", "a", 5),  # a partial first view: refined
        _view("b:0", "b", 25),  # placed from more already: kept
        _view("c:0", "c", None),  # stored before the count was kept: kept
        _view("now:2", "now", 1),  # this frame's own: the union above handles it
        _view("a:0", "a", 5),  # the same view through another piece: once
    ]
    a = _associator([_Placed("now:0", keys, views, 5, 50)], {"a": shift, "b": np.eye(4)})
    a._refine_positions()
    assert [(w[0], w[2], w[3], w[4]) for w in a._graph.writes] == [("a:0", 20, 5, 50)]
    centre = voxel_centres(keys).mean(axis=0)
    assert [a._graph.writes[0][1][k] for k in "xyz"] == pytest.approx(
        (centre + [0.03, 0.0, 0.0]).tolist()
    )


def test_a_single_piece_without_earlier_views_writes_nothing() -> None:
    a = _associator([_Placed("now:0", _keys(1.0, 5), [], 5, 50)], {})
    a._refine_positions()
    assert a._graph.writes == []


def _stored(db, seg_id: str, frame_id: str, keys: np.ndarray, position, voxels) -> None:
    """A segment of instance 5 (class 50) as stored: light document and voxels."""
    from bson import Binary

    from worker.descriptors import encode_keys

    index = int(seg_id.split(":")[1])

    db["segments"].insert_one({
        "_id": seg_id, "map_id": "m", "frame_id": frame_id, "stamp": 1.0, "index": index,
        "instance_id": 5, "class_id": 50, "position": position, "position_voxels": voxels,
    })  # fmt: skip
    db["segment_descriptors"].insert_one({"_id": seg_id, "voxels": Binary(encode_keys(keys))})


def test_after_a_merge_an_earlier_frames_pieces_share_the_best_position(wire_db) -> None:
    """Instances merged into 5 now: frame "f" held a piece of each (placed apart), so both
    take their union's centre; in frame "g" one piece was placed from more voxels than the
    union (fused with further views), so the other takes that; a frame with one piece,
    this frame's own pieces (``_refine_positions`` places them) and a frame none of the
    absorbed segments were in ("k") are left alone. Through the real store: the positions
    read back, and the instance's first sighting follows."""
    from migrations.runner import apply_all
    from service.store import Store
    from worker.jobs.associate import DescriptorCache
    from worker.jobs.graph_updates import GraphWrites

    db = wire_db  # the bulk writes need a server (mongomock has no bulk_write of them)
    apply_all(db)
    store = Store(db)
    left, right = _keys(1.0, 10), _keys(1.2, 30)
    at = {"x": 9.0, "y": 9.0, "z": 9.0}
    _stored(db, "f:0", "f", left, {"x": 1.05, "y": 1.0, "z": 0.5}, 10)
    _stored(db, "f:1", "f", right, {"x": 1.35, "y": 1.0, "z": 0.5}, 30)
    _stored(db, "g:0", "g", left, at, 90)
    _stored(db, "g:1", "g", right, {"x": 1.35, "y": 1.0, "z": 0.5}, 30)
    _stored(db, "h:0", "h", left, {"x": 1.05, "y": 1.0, "z": 0.5}, 10)
    _stored(db, "now:0", "now", left, {"x": 1.05, "y": 1.0, "z": 0.5}, 10)
    _stored(db, "now:1", "now", right, {"x": 1.35, "y": 1.0, "z": 0.5}, 30)
    _stored(db, "k:0", "k", left, {"x": 1.05, "y": 1.0, "z": 0.5}, 10)  # frames the merged
    _stored(db, "k:1", "k", right, {"x": 1.35, "y": 1.0, "z": 0.5}, 30)  # one never held
    db["instances"].insert_one({"_id": 5, "map_id": "m", "class_id": 50,
                                "first_seen": {"segment_id": "f:0", "position": {}}})  # fmt: skip
    a = _associator([], {})
    a.store, a.descriptors, a._graph = store, DescriptorCache(), GraphWrites(store)
    a._place_merged(5, 50, ["f:1", "g:0", "h:0"])  # what the merged instance had held
    a._graph.flush()
    got = {d["_id"]: d for d in db["segments"].find()}
    union = voxel_centres(np.unique(np.concatenate([left, right]))).mean(axis=0)
    for seg_id in ("f:0", "f:1"):
        assert [got[seg_id]["position"][k] for k in "xyz"] == pytest.approx(union.tolist())
        assert got[seg_id]["position_voxels"] == 40
    assert got["g:0"]["position"] == at and got["g:1"]["position"] == at
    assert got["g:1"]["position_voxels"] == 90
    assert got["h:0"]["position_voxels"] == 10 and got["now:0"]["position_voxels"] == 10
    assert got["k:0"]["position_voxels"] == 10  # not read: not a frame the merge touched
    first = db["instances"].find_one({"_id": 5})["first_seen"]["position"]
    assert [first[k] for k in "xyz"] == pytest.approx(union.tolist())


def test_refine_positions_places_the_merged_instances_earlier_frames(monkeypatch) -> None:
    """Each instance merged into this frame is placed once, under its surviving id, with
    the segments every instance merged into it held."""
    a = _associator([], {})
    a._absorbed = {7: ["a:1"], 5: ["b:1"], 9: ["c:1", "c:2"]}  # 7 was merged into 5 since
    calls: list[tuple[int, int, list[str]]] = []
    monkeypatch.setattr(a, "_place_merged", lambda iid, cid, seg: calls.append((iid, cid, seg)))
    a._refine_positions()
    assert sorted((i, c, sorted(s)) for i, c, s in calls) == [
        (5, 50, ["a:1", "b:1"]), (9, 50, ["c:1", "c:2"])
    ]  # fmt: skip
