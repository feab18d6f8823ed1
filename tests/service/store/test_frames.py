"""The frames repository: exact times, duplicate ids, states, paging, depth grids, views."""

from __future__ import annotations

from datetime import UTC, datetime, timedelta

import numpy as np
import pytest

from models.common import Intrinsics, Pose, Quaternion, Vec3
from models.frames import FrameDoc, FrameState, FrameSummary, ImageInfo
from service.errors import AlreadyExists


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


def test_depth_grid_round_trip():
    from service.store.frames import decode_depth_grid, encode_depth_grid

    grid = (np.arange(30 * 40, dtype=np.uint16) * 7).reshape(30, 40)
    stored = encode_depth_grid(grid)
    assert stored["shape"] == [30, 40] and len(stored["mm"]) < grid.nbytes
    back = decode_depth_grid(stored)
    assert back is not None and back.dtype == np.uint16 and (back == grid).all()
    assert decode_depth_grid(None) is None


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
    got = [(v["id"], v["stamp"] - t) for v in store.frames.views("m1", t + 1, t + 3, page=page)]
    assert sorted(i for i, _ in got) == ["b", "c", "d", "f", "g", "h", "q"]  # each once
    assert [s for _, s in got] == sorted((s for _, s in got), reverse=True)
    views = store.frames.views("m1", t, t + 9, page=page)
    assert next(views)["id"] == "z"  # read lazily: the first page answers the first frame


def test_unfinished_before_orders_by_stamp_then_id(store):
    """What a frame waits for (worker/jobs/frame_order.py): the map's queued or processing
    frames before it by (stamp, id); with planes_pending only those whose planes are not in
    the map yet."""
    t0 = datetime(2026, 12, 14, 10, 0, tzinfo=UTC)
    for fid, seconds, state, map_id in [
        ("a", 0, FrameState.PROCESSED, "m1"),
        ("b", 1, FrameState.PROCESSING, "m1"),
        ("c", 2, FrameState.QUEUED, "m1"),
        ("c2", 2, FrameState.QUEUED, "m1"),  # same stamp, later id
        ("d", 3, FrameState.QUEUED, "m1"),
        ("x", 0, FrameState.QUEUED, "m2"),  # another map
        ("e", 1, FrameState.FAILED, "m1"),
    ]:
        store.frames.insert(
            frame_doc(fid, stamp=t0 + timedelta(seconds=seconds), state=state, map_id=map_id)
        )
    store.frames.mark_planes_done("b")

    def ids(fid, seconds, **kw):
        found = store.frames.unfinished_before("m1", t0 + timedelta(seconds=seconds), fid, **kw)
        return [f.id for f in found]

    assert ids("c2", 2) == ["b", "c"]
    assert ids("c", 2) == ["b"]
    assert ids("d", 3) == ["b", "c", "c2"]
    assert ids("d", 3, planes_pending=True) == ["c", "c2"]
    assert ids("a", 0) == []
