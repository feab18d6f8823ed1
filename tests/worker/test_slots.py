"""A worker's job slots in one process: the job limit, a slot's crash, the process-local
queue in front of a database lock, and the slots' thread priorities."""

from __future__ import annotations

import os
import sys
import threading
import time
from typing import Any

import pytest

from migrations.runner import apply_all
from service.queue import JobManager
from service.queue.registry import JobContext, JobRegistry
from service.store import Store
from service.store.locks import LockTimeout
from worker import priority
from worker.main import Worker


def _worker(db: Any, registry: JobRegistry, jobs: JobManager | None = None, **kw: Any) -> Worker:
    apply_all(db)
    return Worker(
        Store(db),
        jobs or JobManager(db, lease_s=5.0),
        registry,
        poll_interval_s=0.02,
        heartbeat_interval_s=1.0,
        **kw,
    )


def _registry(seen: list[str]) -> JobRegistry:
    def note(ctx: JobContext, params: dict[str, Any]) -> dict[str, Any]:
        seen.append(ctx.job.id)
        time.sleep(0.05)
        return {}

    registry = JobRegistry()
    registry.register("note", note)
    return registry


def test_max_jobs_is_exact_with_three_slots(wire_db):
    seen: list[str] = []
    worker = _worker(wire_db, _registry(seen), slots=3)
    for i in range(10):
        worker.jobs.enqueue("note", {"i": i})
    assert worker.run(max_jobs=4) == 4
    assert len(seen) == 4
    counts = worker.jobs.count_by_state()
    assert counts["done"] == 4 and counts["queued"] == 6


def test_idle_exit_with_slots_runs_everything_once(wire_db):
    seen: list[str] = []
    worker = _worker(wire_db, _registry(seen), slots=2)
    ids = [worker.jobs.enqueue("note", {"i": i}).id for i in range(7)]
    assert worker.run(idle_exit=True) == 7
    assert sorted(seen) == sorted(ids)


def test_a_failing_claim_stops_the_worker_and_is_raised(wire_db):
    class Broken(JobManager):
        def claim(self, *args: Any, **kwargs: Any) -> Any:
            raise ConnectionError("database gone")

    worker = _worker(wire_db, _registry([]), Broken(wire_db, lease_s=5.0), slots=2)
    with pytest.raises(ConnectionError, match="database gone"):
        worker.run()
    assert wire_db["workers"].count_documents({}) == 0  # unregistered all the same


def test_zero_slots_are_refused(wire_db):
    with pytest.raises(ValueError, match="at least one"):
        _worker(wire_db, _registry([]), slots=0)


def test_threads_of_one_process_hold_a_lock_one_at_a_time(wire_db):
    store = Store(wire_db)
    inside: list[int] = []
    overlaps: list[int] = []

    def hold(n: int) -> None:
        with store.locks.hold("map:x", f"job-{n}", ttl_s=10):
            inside.append(n)
            if len(inside) > 1:
                overlaps.append(n)
            time.sleep(0.05)
            inside.remove(n)

    threads = [threading.Thread(target=hold, args=(n,)) for n in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert overlaps == []
    assert wire_db["locks"].find_one({"_id": "map:x"})["owner"] is None  # released


def test_a_thread_waiting_on_the_process_lock_times_out(wire_db):
    store = Store(wire_db)
    held = threading.Event()
    done = threading.Event()

    def holder() -> None:
        with store.locks.hold("map:y", "first", ttl_s=10):
            held.set()
            done.wait(5)

    t = threading.Thread(target=holder)
    t.start()
    held.wait(5)
    try:
        with pytest.raises(LockTimeout):
            with store.locks.hold("map:y", "second", ttl_s=10, wait_s=0.2):
                pytest.fail("two holders")
    finally:
        done.set()
        t.join()
    with store.locks.hold("map:y", "second", ttl_s=10, wait_s=1):  # free again
        assert wire_db["locks"].find_one({"_id": "map:y"})["owner"] == "second"


@pytest.mark.skipif(sys.platform != "linux", reason="per-thread nice values are Linux's")
def test_slot_threads_run_nicer_except_when_urgent(monkeypatch):
    monkeypatch.setitem(priority._state, "enabled", False)
    seen: dict[str, int] = {}

    def slot() -> None:
        tid = threading.get_native_id()
        priority.enable_for_this_thread()
        seen["background"] = os.getpriority(os.PRIO_PROCESS, tid)
        with priority.urgent():
            seen["urgent"] = os.getpriority(os.PRIO_PROCESS, tid)
            seen["enabled"] = priority.enabled()
        seen["after"] = os.getpriority(os.PRIO_PROCESS, tid)

    t = threading.Thread(target=slot)
    t.start()
    t.join()
    base = os.getpriority(os.PRIO_PROCESS, 0)
    assert seen["background"] == min(base + priority.BACKGROUND_NICE, 19)
    assert seen["after"] == seen["background"]
    if seen["enabled"]:  # allowed to lower a nice value (CAP_SYS_NICE, e.g. root)
        assert seen["urgent"] == base
    else:  # not allowed: priorities are off, the thread stays as it was
        assert seen["urgent"] == seen["background"]
    assert os.getpriority(os.PRIO_PROCESS, threading.get_native_id()) == base  # this thread


def test_urgent_is_a_no_op_unless_enabled(monkeypatch):
    monkeypatch.setitem(priority._state, "enabled", False)
    before = os.getpriority(os.PRIO_PROCESS, threading.get_native_id())
    with priority.urgent():
        assert os.getpriority(os.PRIO_PROCESS, threading.get_native_id()) == before
