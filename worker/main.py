"""The worker main loop: claim a job, run its handler, record the outcome; heartbeat the
lease from a side thread; recover stalled jobs; stop cleanly on SIGTERM/SIGINT.

A worker runs ``slots`` jobs at a time (``OBJECTWORLD_WORKER_JOBS``), each slot a thread of
the one process, sharing its caches: while one job waits for the database (a frame's
association sends about fifty commands), another computes. With one slot the jobs run in
the main thread."""

from __future__ import annotations

import logging
import os
import signal
import socket
import threading
import time
import traceback
from dataclasses import dataclass, field
from types import FrameType
from typing import Any

from models.clock import new_id, utcnow
from models.jobs import JobState
from service.ingest import repair_unqueued
from service.queue.jobs import Job, JobDeferred
from service.queue.manager import JobManager, worker_id_prefix
from service.queue.registry import JobRegistry
from service.queue.retry import RetryPolicy
from service.store import Store
from worker import priority

log = logging.getLogger(__name__)

HEARTBEAT_INTERVAL_S = 10.0
POLL_INTERVAL_S = 0.2
#: How often a worker looks for stalled jobs and frames that lost their enqueue.
MAINTENANCE_INTERVAL_S = 5.0
#: Least time between two progress writes of one job.
PROGRESS_MIN_INTERVAL_S = 0.5


class ShutdownNow(BaseException):
    """Second stop signal: abandon the running job (it is released, not failed)."""


@dataclass
class RunContext:
    """Handed to a job handler: the store, the job, progress reporting, lease state."""

    store: Store
    job: Job
    jobs: JobManager
    worker_id: str
    _lost: threading.Event = field(default_factory=threading.Event)
    _last_progress: float = 0.0

    def progress(self, fraction: float, stage: str) -> None:
        now = time.monotonic()
        if fraction < 1.0 and now - self._last_progress < PROGRESS_MIN_INTERVAL_S:
            return
        self._last_progress = now
        if not self.jobs.report_progress(self.job.id, self.worker_id, fraction, stage):
            self._lost.set()

    @property
    def lease_lost(self) -> bool:
        return self._lost.is_set()


class Worker:
    """Runs jobs of the registered kinds until ``stop`` is set."""

    def __init__(
        self,
        store: Store,
        jobs: JobManager,
        registry: JobRegistry,
        *,
        policy: RetryPolicy | None = None,
        worker_id: str | None = None,
        poll_interval_s: float = POLL_INTERVAL_S,
        heartbeat_interval_s: float = HEARTBEAT_INTERVAL_S,
        maintenance_interval_s: float = MAINTENANCE_INTERVAL_S,
        slots: int = 1,
    ) -> None:
        if slots < 1:
            raise ValueError("a worker needs at least one job slot")
        self.store = store
        self.jobs = jobs
        self.registry = registry
        self.policy = policy or RetryPolicy()
        self.worker_id = worker_id or (
            worker_id_prefix(socket.gethostname(), os.getpid()) + new_id("w")[2:10]
        )
        self.poll_interval_s = poll_interval_s
        self.heartbeat_interval_s = heartbeat_interval_s
        self.maintenance_interval_s = maintenance_interval_s
        self.slots = slots
        self.stop = threading.Event()
        self._running: dict[int, RunContext] = {}  # by the thread running the job
        self._last_maintenance = 0.0
        self._count = threading.Lock()
        self._started = 0  # jobs claimed, against ``max_jobs``
        self._crash: BaseException | None = None  # what ended a slot thread
        self.processed = 0

    @property
    def busy(self) -> bool:
        """Whether a job is running."""
        return bool(self._running)

    # -- loop ------------------------------------------------------------------------------
    def run(self, *, max_jobs: int | None = None, idle_exit: bool = False) -> int:
        """Work until stopped (or ``max_jobs`` done, or idle with ``idle_exit``)."""
        self.jobs.register_worker(
            self.worker_id,
            {"host": socket.gethostname(), "pid": os.getpid(), "kinds": self.registry.names()},
        )
        beat = threading.Thread(target=self._heartbeat_loop, name="heartbeat", daemon=True)
        beat.start()
        log.info("worker started", extra={"action": "worker_start", "worker_id": self.worker_id})
        try:
            if self.slots == 1:
                self._serial(max_jobs, idle_exit)
            else:
                self._parallel(max_jobs, idle_exit)
        finally:
            self.stop.set()
            beat.join(timeout=self.heartbeat_interval_s + 1)
            self.jobs.unregister_worker(self.worker_id)
            log.info("worker stopped", extra={"action": "worker_stop", "worker_id": self.worker_id})
        return self.processed

    def _serial(self, max_jobs: int | None, idle_exit: bool) -> None:
        while not self.stop.is_set():
            self._maintenance()
            if self.run_one():
                if max_jobs is not None and self.processed >= max_jobs:
                    break
                continue
            if idle_exit:
                break
            self.stop.wait(self.poll_interval_s)

    def _parallel(self, max_jobs: int | None, idle_exit: bool) -> None:
        """``slots`` threads claim and run jobs; this one does the maintenance and, on a
        second stop signal (ShutdownNow), releases the running jobs before leaving."""
        threads = [
            threading.Thread(
                target=self._slot, args=(max_jobs, idle_exit), name=f"job-{i}", daemon=True
            )
            for i in range(self.slots)
        ]
        for t in threads:
            t.start()
        try:
            while any(t.is_alive() for t in threads):
                self._maintenance()
                self.stop.wait(self.poll_interval_s)
                if self.stop.is_set():  # let the running jobs finish
                    for t in threads:
                        t.join(timeout=self.poll_interval_s)
        except ShutdownNow:
            for ctx in list(self._running.values()):
                self.jobs.release(ctx.job.id, self.worker_id)
                log.warning("job released on shutdown", extra={"job_id": ctx.job.id})
            raise
        if self._crash is not None:
            raise self._crash

    def _slot(self, max_jobs: int | None, idle_exit: bool) -> None:
        priority.enable_for_this_thread()
        try:
            while not self.stop.is_set():
                with self._count:
                    if max_jobs is not None and self._started >= max_jobs:
                        return
                    self._started += 1
                if self.run_one():
                    continue
                with self._count:
                    self._started -= 1
                if idle_exit:
                    return
                self.stop.wait(self.poll_interval_s)
        except BaseException as exc:  # e.g. the database gone: the worker stops, as in serial
            self._crash = exc
            self.stop.set()

    def run_one(self) -> bool:
        """Claim and run one job; False when none was due."""
        job = self.jobs.claim(self.worker_id, self.registry.names())
        if job is None:
            return False
        if self._execute(job):
            with self._count:
                self.processed += 1
        return True

    def _execute(self, job: Job) -> bool:
        """Run ``job`` and record its outcome; False if it was deferred (not run)."""
        spec = self.registry.get(job.kind)
        assert spec is not None  # only registered kinds are claimed
        ctx = RunContext(self.store, job, self.jobs, self.worker_id)
        self._running[threading.get_ident()] = ctx
        extra = {"action": "run", "job_id": job.id, "kind": job.kind, "attempt": job.attempts}
        log.debug("job started", extra=extra)
        start = time.perf_counter()
        try:
            result = spec.handler(ctx, job.params)
        except ShutdownNow:
            self.jobs.release(job.id, self.worker_id)
            log.warning("job released on shutdown", extra=extra)
            raise
        except JobDeferred as deferred:  # another job must run first: not a failure
            self.jobs.release(job.id, self.worker_id, run_at=deferred.run_at)
            log.debug("job deferred: %s", deferred, extra=extra)
            instead = (
                self.jobs.claim_id(deferred.instead, self.worker_id) if deferred.instead else None
            )
            if instead is None:
                return False
            self._running.pop(threading.get_ident(), None)
            return self._execute(instead)  # the earlier one, at once
        except Exception as exc:  # the job boundary: any failure is recorded, never lost
            self._record_failure(job, exc, extra)
        else:
            if not self.jobs.finish(job.id, self.worker_id, result or {}):
                log.warning("lease lost before finish; result dropped", extra=extra)
            else:  # one line a job at INFO: what `docker compose logs worker` shows
                ms = round((time.perf_counter() - start) * 1000)
                where: dict[str, Any] = {
                    k: job.params[k] for k in ("frame_id", "map_id") if k in job.params
                }
                log.info("job done", extra={**extra, **where, "ms": ms})
        finally:
            self._running.pop(threading.get_ident(), None)
            self.store.stats.observe("job_run", time.perf_counter() - start)
        return True

    def _record_failure(self, job: Job, exc: Exception, extra: dict[str, Any]) -> None:
        text = "".join(traceback.format_exception_only(type(exc), exc)).strip()
        detail = text + "\n" + "".join(traceback.format_tb(exc.__traceback__)[-5:])
        decision = self.policy.decide(exc, job.attempts, utcnow(), max_attempts=job.max_attempts)
        state = self.jobs.fail(
            job, self.worker_id, detail, retry_at=decision.at if decision else None
        )
        log.warning("job failed: %s", text, extra={**extra, "state": str(state)})
        if state == JobState.DEAD:
            self._dead(self.jobs.get(job.id) or job)

    def _dead(self, job: Job) -> None:
        spec = self.registry.get(job.kind)
        if spec is not None and spec.on_dead is not None:
            try:
                spec.on_dead(self.store, job)
            except Exception:  # a failing hook must not take the worker down
                log.exception("on_dead hook failed", extra={"action": "dead", "job_id": job.id})

    # -- side work ---------------------------------------------------------------------------
    def _maintenance(self) -> None:
        now = time.monotonic()
        if now - self._last_maintenance < self.maintenance_interval_s:
            return
        self._last_maintenance = now
        for job in self.jobs.recover_stalled():
            if job.state == JobState.DEAD:
                self._dead(job)
        repair_unqueued(self.store, self.jobs)

    def _heartbeat_loop(self) -> None:
        while not self.stop.wait(self.heartbeat_interval_s):
            running = list(self._running.values())
            try:
                for ctx in running:
                    if not self.jobs.heartbeat(ctx.job.id, self.worker_id):
                        ctx._lost.set()
                self.jobs.worker_heartbeat(self.worker_id, running[0].job.id if running else None)
            except Exception:  # the database may blink; the next beat retries
                log.exception("heartbeat failed", extra={"action": "heartbeat"})


def install_signal_handlers(worker: Worker) -> None:
    """First SIGTERM/SIGINT: finish the current job, then exit. Second: release it and exit."""

    def handler(signum: int, _frame: FrameType | None) -> None:
        if worker.stop.is_set() and worker.busy:
            raise ShutdownNow
        log.info("stop requested (signal %d)", signum, extra={"action": "signal"})
        worker.stop.set()

    signal.signal(signal.SIGTERM, handler)
    signal.signal(signal.SIGINT, handler)
