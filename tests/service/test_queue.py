"""JobManager and RetryPolicy semantics on every backend, with a controlled clock."""

from __future__ import annotations

from datetime import UTC, datetime, timedelta

import pytest

from migrations.runner import apply_all
from models.jobs import JobState
from service.queue import JobManager, PermanentJobError, RetryPolicy


class Clock:
    def __init__(self) -> None:
        self.now = datetime(2026, 12, 14, 12, 0, tzinfo=UTC)

    def __call__(self) -> datetime:
        return self.now

    def advance(self, seconds: float) -> None:
        self.now += timedelta(seconds=seconds)


@pytest.fixture
def clock():
    return Clock()


@pytest.fixture
def jobs(db, clock):
    apply_all(db)
    return JobManager(db, lease_s=10.0, default_max_attempts=3, clock=clock)


def test_claim_order_priority_then_age(jobs, clock):
    a = jobs.enqueue("k", {"n": 1})
    clock.advance(1)
    b = jobs.enqueue("k", {"n": 2}, priority=5)
    clock.advance(1)
    c = jobs.enqueue("k", {"n": 3})
    later = jobs.enqueue("k", {"n": 4}, run_at=clock.now + timedelta(seconds=60))
    other = jobs.enqueue("other")
    got = [jobs.claim("w", ["k"]) for _ in range(4)]
    assert [j.id if j else None for j in got] == [b.id, a.id, c.id, None]
    assert got[0].state == JobState.RUNNING and got[0].attempts == 1
    assert got[0].lease_expires_at == clock.now + timedelta(seconds=10)
    clock.advance(61)
    assert jobs.claim("w", ["k"]).id == later.id
    assert jobs.claim("w", ["other"]).id == other.id


def test_enqueue_with_id_is_idempotent(jobs):
    first = jobs.enqueue("k", {"x": 1}, job_id="j_fixed")
    second = jobs.enqueue("k", {"x": 2}, job_id="j_fixed")
    assert second.id == first.id and second.params == {"x": 1}
    assert jobs.count_by_state()["queued"] == 1


def test_finish_requires_ownership(jobs):
    job = jobs.enqueue("k")
    claimed = jobs.claim("w1", ["k"])
    assert not jobs.finish(job.id, "w2", {"r": 1})
    assert jobs.finish(claimed.id, "w1", {"r": 1})
    done = jobs.get(job.id)
    assert done.state == JobState.DONE and done.result == {"r": 1}
    assert done.progress == {"fraction": 1.0, "stage": "done"}


def test_heartbeat_extends_lease_and_expiry_requeues(jobs, clock):
    job = jobs.enqueue("k")
    jobs.claim("w1", ["k"])
    clock.advance(8)
    assert jobs.heartbeat(job.id, "w1")
    clock.advance(8)
    assert jobs.recover_stalled() == []  # lease was extended to t+18
    clock.advance(3)
    recovered = jobs.recover_stalled()
    assert [j.id for j in recovered] == [job.id] and recovered[0].state == JobState.QUEUED
    assert "lease expired" in recovered[0].error
    assert not jobs.heartbeat(job.id, "w1")  # the old owner learns it lost the job
    again = jobs.claim("w2", ["k"])
    assert again.id == job.id and again.attempts == 2


def test_the_jobs_of_a_worker_seen_to_die_are_handed_back_at_once(jobs, clock):
    from service.queue.manager import worker_id_prefix

    jobs.enqueue("k"), jobs.enqueue("k")
    mine = jobs.claim(worker_id_prefix("host", 123) + "slot1", ["k"])
    other = jobs.claim(worker_id_prefix("host", 1234) + "slot1", ["k"])  # pid 1234 lives
    assert jobs.recover_stalled() == []  # leases still running
    assert jobs.expire_leases(worker_id_prefix("host", 123)) == 1
    assert [j.id for j in jobs.recover_stalled()] == [mine.id]  # no clock advanced
    assert jobs.get(mine.id).state == JobState.QUEUED
    assert jobs.get(other.id).state == JobState.RUNNING


def test_expired_lease_on_last_attempt_dead_letters(jobs, clock):
    job = jobs.enqueue("k", max_attempts=1)
    jobs.claim("w1", ["k"])
    clock.advance(11)
    recovered = jobs.recover_stalled()
    assert [j.id for j in recovered] == [job.id]
    assert recovered[0].state == JobState.DEAD and recovered[0].finished_at == clock.now


def test_fail_retries_then_dead_letters(jobs, clock):
    policy = RetryPolicy(max_attempts=3, base_delay_s=2.0, max_delay_s=300.0)
    job = jobs.enqueue("k")
    states = []
    for attempt in range(1, 4):
        claimed = jobs.claim("w", ["k"])
        assert claimed is not None and claimed.attempts == attempt
        decision = policy.decide(RuntimeError("x"), claimed.attempts, clock.now)
        states.append(
            jobs.fail(claimed, "w", f"error {attempt}", retry_at=decision.at if decision else None)
        )
        if decision:
            assert jobs.claim("w", ["k"]) is None  # backoff: not due yet
            clock.advance(policy.delay_s(attempt))
    assert states == [JobState.QUEUED, JobState.QUEUED, JobState.DEAD]
    dead = jobs.get(job.id)
    assert dead.error == "error 3"
    assert [e["message"] for e in dead.errors] == ["error 1", "error 2", "error 3"]
    assert dead.to_public().errors[0].attempt == 1
    assert jobs.retry(job.id) and jobs.get(job.id).state == JobState.QUEUED
    assert jobs.get(job.id).attempts == 0


def test_release_does_not_count_an_attempt(jobs):
    job = jobs.enqueue("k")
    jobs.claim("w", ["k"])
    assert jobs.release(job.id, "w")
    again = jobs.get(job.id)
    assert again.state == JobState.QUEUED and again.attempts == 0


def test_progress_and_cancel(jobs, clock):
    job = jobs.enqueue("k")
    clock.advance(1)
    queued = jobs.enqueue("k")
    assert jobs.claim("w", ["k"]).id == job.id
    assert jobs.report_progress(job.id, "w", 0.4, "segmenting")
    assert jobs.get(job.id).to_public().progress.stage == "segmenting"
    assert not jobs.report_progress(job.id, "other", 0.5, "x")
    assert jobs.cancel(queued.id) and not jobs.cancel(job.id)
    assert jobs.count_by_state()["cancelled"] == 1


def test_list_and_workers(jobs, clock):
    ids = [jobs.enqueue("k").id for _ in range(5)]
    page = jobs.page(limit=3)
    rest = jobs.page(limit=3, after=page[-1].id)
    assert [j.id for j in page + rest] == sorted(ids)
    jobs.register_worker("w1", {"pid": 1})
    clock.advance(30)
    jobs.register_worker("w2", {"pid": 2})
    assert [w["_id"] for w in jobs.live_workers(10)] == ["w2"]
    jobs.worker_heartbeat("w1", None)
    assert len(jobs.live_workers(10)) == 2
    jobs.unregister_worker("w1")
    assert [w["_id"] for w in jobs.live_workers(10)] == ["w2"]


def test_retry_policy_backoff_formula():
    policy = RetryPolicy(max_attempts=5, base_delay_s=2.0, max_delay_s=10.0)
    now = datetime(2026, 1, 1, tzinfo=UTC)
    assert [policy.delay_s(n) for n in range(1, 6)] == [2.0, 4.0, 8.0, 10.0, 10.0]
    assert policy.decide(ValueError(), 1, now).at == now + timedelta(seconds=2)
    assert policy.decide(ValueError(), 5, now) is None
    assert policy.decide(PermanentJobError("bad data"), 1, now) is None
    assert policy.decide(ValueError(), 2, now, max_attempts=2) is None


def test_a_worker_logs_one_info_line_per_job_done(wire_db, caplog):
    import logging

    from service.queue.registry import JobRegistry
    from service.store import Store
    from worker.main import Worker

    registry = JobRegistry()
    registry.register("k", lambda ctx, params: {"ok": 1})
    manager = JobManager(wire_db)
    manager.enqueue("k", {"frame_id": "f1", "map_id": "m"})
    worker = Worker(Store(wire_db), manager, registry, worker_id="w-test")
    with caplog.at_level(logging.INFO, logger="worker.main"):
        assert worker.run_one()
    done = [r for r in caplog.records if r.getMessage() == "job done"]
    assert len(done) == 1 and done[0].frame_id == "f1" and done[0].map_id == "m"
    assert done[0].ms >= 0


def test_a_released_job_is_due_at_its_time_behind_those_due_before(jobs, clock):
    """release(run_at=...) (a job deferred itself): the attempt does not count, and it is
    claimed after the jobs due before that time, though it was queued first."""
    a = jobs.enqueue("k", {"n": 1})
    clock.advance(1)
    b = jobs.enqueue("k", {"n": 2})
    assert jobs.claim("w", ["k"]).id == a.id
    assert jobs.release(a.id, "w", run_at=clock.now + timedelta(seconds=5))
    assert jobs.get(a.id).attempts == 0
    assert jobs.states([a.id, b.id, "nope"]) == {
        a.id: (JobState.QUEUED, clock.now + timedelta(seconds=5)),
        b.id: (JobState.QUEUED, clock.now - timedelta(seconds=0)),
    }
    assert jobs.claim("w", ["k"]).id == b.id
    assert jobs.claim("w", ["k"]) is None  # a is not due yet
    clock.advance(5)
    assert jobs.claim("w", ["k"]).id == a.id
    assert not jobs.release(a.id, "other")  # only the owner gives it back
    assert jobs.claim_id(b.id, "w") is None  # running: not queued
    assert jobs.release(a.id, "w")
    assert jobs.claim_id(a.id, "w").id == a.id
