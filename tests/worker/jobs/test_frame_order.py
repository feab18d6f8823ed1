"""A map's frames pass the ordered stages in stamp order (worker/jobs/frame_order.py):
waiting on a running earlier frame, deferring to a queued one, never on a finished one."""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass
from datetime import UTC, datetime, timedelta

import pytest

from migrations.runner import apply_all
from models.frames import FrameState
from service.queue import JobManager
from service.queue.jobs import Job, JobDeferred
from service.store import Store
from tests.helpers import frames as f
from tests.helpers.app import process_all
from tests.service.store.test_frames import frame_doc
from worker.jobs import frame_order

T0 = datetime(2026, 12, 14, 10, 0, tzinfo=UTC)


@dataclass
class Ctx:
    store: Store
    job: Job
    jobs: JobManager


@pytest.fixture
def queue(wire_db):
    apply_all(wire_db)
    return Store(wire_db), JobManager(wire_db)


def add(store: Store, jobs: JobManager, fid: str, seconds: float) -> Job:
    job = jobs.enqueue("process_frame", {"frame_id": fid}, job_id=f"j_{fid}")
    store.frames.insert(frame_doc(fid, stamp=T0 + timedelta(seconds=seconds), job_id=job.id))
    return job


def test_a_frame_defers_to_the_earliest_queued_one(queue):
    store, jobs = queue
    add(store, jobs, "middle", 1)
    add(store, jobs, "early", 0)
    late = add(store, jobs, "late", 2)
    with pytest.raises(JobDeferred) as raised:
        frame_order.wait_turn(Ctx(store, late, jobs), store.frames.get("late"), "planes")
    assert raised.value.instead == "j_early"  # the worker takes that one instead


def test_a_frame_waits_for_a_running_earlier_one_then_goes_on(queue, monkeypatch):
    store, jobs = queue
    add(store, jobs, "early", 0)
    late = add(store, jobs, "late", 1)
    assert jobs.claim("w", ["process_frame"]).id == "j_early"
    store.frames.set_state("early", FrameState.PROCESSING)
    ctx = Ctx(store, late, jobs)
    frame = store.frames.get("late")

    def finish_planes() -> None:
        time.sleep(0.4)
        store.frames.mark_planes_done("early")

    threading.Thread(target=finish_planes).start()
    waited = frame_order.wait_turn(ctx, frame, frame_order.PLANES)
    assert 0.3 < waited < 5
    # association waits for the whole frame: here past the bound, so it is deferred
    monkeypatch.setattr(frame_order, "WAIT_S", 0.2)
    with pytest.raises(JobDeferred, match="waited"):
        frame_order.wait_turn(ctx, frame, frame_order.GRAPH)
    store.frames.set_state("early", FrameState.PROCESSED)
    assert frame_order.wait_turn(ctx, frame, frame_order.GRAPH) < 0.2


def test_failed_cancelled_and_orphaned_frames_hold_nothing_back(queue):
    store, jobs = queue
    dead = add(store, jobs, "dead", 0)  # its job is dead but the frame was left processing
    assert jobs.claim("w", ["process_frame"]).id == dead.id
    jobs.fail(jobs.get(dead.id) or dead, "w", "boom", retry_at=None)
    store.frames.set_state("dead", FrameState.PROCESSING)
    add(store, jobs, "failed", 1)
    store.frames.set_state("failed", FrameState.FAILED)
    add(store, jobs, "cancelled", 2)
    jobs.cancel("j_cancelled")
    store.frames.insert(frame_doc("orphan", stamp=T0 + timedelta(seconds=3), job_id="j_none"))
    late = add(store, jobs, "late", 9)
    ctx = Ctx(store, late, jobs)
    assert frame_order.wait_turn(ctx, store.frames.get("late"), frame_order.GRAPH) < 1


def test_frames_posted_out_of_order_are_processed_in_stamp_order(api):
    """One worker, frames posted newest first: each job defers to the earlier frame, so the
    map's frames are processed oldest first, and no attempt is spent on the waiting."""
    for i in (2, 1, 0):
        r = api.http.post(
            "/v1/frames",
            headers=api.headers("robot"),
            **f.multipart(
                f.meta(frame_id=f"o{i}", stamp=f"2026-12-14T10:31:0{i}Z"),
                f.color_png(seed=i),
                f.depth_png(),
            ),
        )
        assert r.status_code == 202, r.text
    assert process_all(api) == 3
    frames = [api.ctx.store.frames.get(f"o{i}") for i in range(3)]
    assert [fr.state for fr in frames] == [FrameState.PROCESSED] * 3
    done = [fr.processed_at for fr in frames]
    assert done == sorted(done)
    assert [api.ctx.jobs.get(fr.job_id).attempts for fr in frames] == [1, 1, 1]


def test_a_frame_behind_one_waiting_out_a_retry_delay_is_due_after_it(queue):
    """The earlier frame's job failed and is due again in a minute: the later one is not
    handed it (it is not due) but deferred until then, instead of spinning."""
    store, jobs = queue
    early = add(store, jobs, "early", 0)
    late = add(store, jobs, "late", 1)
    assert jobs.claim("w", ["process_frame"]).id == early.id
    due = datetime.now(UTC) + timedelta(seconds=60)
    jobs.fail(jobs.get(early.id) or early, "w", "transient", retry_at=due)
    with pytest.raises(JobDeferred) as raised:
        frame_order.wait_turn(Ctx(store, late, jobs), store.frames.get("late"), "graph")
    assert raised.value.instead is None
    assert raised.value.run_at is not None and raised.value.run_at > due
