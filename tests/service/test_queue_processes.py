"""The queue with real worker processes on the embedded server: exactly-once under
contention, recovery of a SIGKILLed worker's job, dead-lettering, graceful stop; the same
with several job slots in one worker."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from migrations.runner import apply_all
from models.jobs import JobState
from service.queue import JobManager

HELPER = Path(__file__).resolve().parents[1] / "helpers" / "queue_worker.py"
ROOT = Path(__file__).resolve().parents[2]


def spawn(uri: str, db_name: str, *extra: str) -> subprocess.Popen[bytes]:
    return subprocess.Popen([sys.executable, str(HELPER), uri, db_name, *extra], cwd=ROOT)


def wait_until(predicate, timeout_s: float = 60.0, poll_s: float = 0.1) -> None:
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            raise TimeoutError("condition not reached")
        time.sleep(poll_s)


@pytest.fixture
def queue(wire_db):
    apply_all(wire_db)
    return JobManager(wire_db, lease_s=2.0)


def test_four_workers_run_200_jobs_exactly_once(wire_uri, wire_db, queue):
    ids = [queue.enqueue("record", {"n": i}).id for i in range(200)]
    procs = [spawn(wire_uri, wire_db.name, "--idle-exit") for _ in range(4)]
    for proc in procs:
        assert proc.wait(120) == 0
    runs = list(wire_db["runs"].find({}, {"job": 1, "pid": 1}))
    assert sorted(r["job"] for r in runs) == sorted(ids)  # each job ran exactly once
    assert queue.count_by_state()["done"] == 200
    assert len({r["pid"] for r in runs}) > 1  # the work was shared


def test_sigkilled_worker_job_reruns_after_lease_expiry(wire_uri, wire_db, queue):
    job = queue.enqueue("hang_once")
    victim = spawn(wire_uri, wire_db.name)
    try:
        wait_until(lambda: wire_db["runs"].count_documents({"job": job.id}) == 1)
        victim.send_signal(signal.SIGKILL)
        victim.wait(10)
        assert queue.get(job.id).state == JobState.RUNNING  # still leased to the dead worker
        rescuer = spawn(wire_uri, wire_db.name)
        try:
            wait_until(lambda: queue.get(job.id).state == JobState.DONE, timeout_s=30)
        finally:
            rescuer.terminate()
            rescuer.wait(10)
    finally:
        if victim.poll() is None:
            victim.kill()
    done = queue.get(job.id)
    assert done.attempts == 2 and done.result == {"attempt": 2}
    assert "lease expired" in done.errors[0]["message"]


def test_always_failing_job_is_dead_lettered_with_its_error(wire_uri, wire_db, queue):
    job = queue.enqueue("fail", {"why": "test"}, max_attempts=3)
    proc = spawn(wire_uri, wire_db.name)
    try:
        wait_until(lambda: queue.get(job.id).state == JobState.DEAD, timeout_s=30)
    finally:
        proc.terminate()
        proc.wait(10)
    dead = queue.get(job.id)
    assert dead.attempts == 3 and len(dead.errors) == 3
    assert "RuntimeError: always fails (test)" in dead.error


def test_sigterm_lets_the_running_job_finish(wire_uri, wire_db, queue):
    job = queue.enqueue("record", {"sleep_s": 1.5})
    proc = spawn(wire_uri, wire_db.name)
    wait_until(lambda: wire_db["runs"].count_documents({"job": job.id}) == 1)
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(20) == 0
    assert queue.get(job.id).state == JobState.DONE
    assert wire_db["workers"].count_documents({}) == 0  # unregistered on the way out


def test_a_worker_with_two_slots_runs_two_jobs_at_once(wire_uri, wire_db, queue):
    ids = [queue.enqueue("record", {"sleep_s": 1.0}).id for _ in range(2)]
    proc = spawn(wire_uri, wire_db.name, "--idle-exit", "--jobs", "2")
    assert proc.wait(60) == 0
    a, b = (wire_db["runs"].find_one({"job": i}) for i in ids)
    assert a["pid"] == b["pid"]  # one process ...
    assert a["began"] < b["ended"] and b["began"] < a["ended"]  # ... both jobs at once
    assert queue.count_by_state()["done"] == 2


def test_slots_share_100_jobs_exactly_once(wire_uri, wire_db, queue):
    ids = [queue.enqueue("record", {"n": i}).id for i in range(100)]
    procs = [spawn(wire_uri, wire_db.name, "--idle-exit", "--jobs", "3") for _ in range(2)]
    for proc in procs:
        assert proc.wait(120) == 0
    assert sorted(r["job"] for r in wire_db["runs"].find({}, {"job": 1})) == sorted(ids)
    assert queue.count_by_state()["done"] == 100


def test_sigterm_lets_every_running_slot_finish(wire_uri, wire_db, queue):
    ids = [queue.enqueue("record", {"sleep_s": 1.5}).id for _ in range(2)]
    proc = spawn(wire_uri, wire_db.name, "--jobs", "2")
    wait_until(lambda: wire_db["runs"].count_documents({}) == 2)
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(20) == 0
    assert [queue.get(i).state for i in ids] == [JobState.DONE, JobState.DONE]
    assert wire_db["workers"].count_documents({}) == 0


def test_second_sigterm_releases_the_running_slots(wire_uri, wire_db, queue):
    ids = [queue.enqueue("hang_once").id for _ in range(2)]
    proc = spawn(wire_uri, wire_db.name, "--jobs", "2")
    try:
        wait_until(lambda: wire_db["runs"].count_documents({}) == 2)
        proc.send_signal(signal.SIGTERM)
        time.sleep(0.3)
        proc.send_signal(signal.SIGTERM)
        proc.wait(20)
    finally:
        if proc.poll() is None:
            proc.kill()
    for i in ids:  # given back at once, without waiting for the lease, and no attempt spent
        job = queue.get(i)
        assert job.state == JobState.QUEUED and job.attempts == 0
