"""``objectworld scheduler``: fires the stored schedules (``schedules``) as jobs.

Several replicas may run (docker-compose can scale it); two mechanisms keep one firing per
slot. A leader lease in ``locks`` ("scheduler", renewed every tick, taken over when it
expires) means one replica works at a time; and each firing is a compare-and-set on the
schedule's ``next_run_at`` with an idempotent job id (schedule id + slot), so even two
replicas that both believe they lead cannot fire a slot twice. A slot missed while no
scheduler ran fires once when one comes back; the next slot is computed from now.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable

from models.clock import new_id
from models.jobs import JobKind
from service.batch import start_scheduled
from service.cron import CronError, next_run
from service.errors import ServiceError
from service.queue.manager import JobManager
from service.store import Store

log = logging.getLogger(__name__)

LEASE_NAME = "scheduler"
LEASE_S = 15.0
POLL_S = 1.0


class Scheduler:
    def __init__(
        self,
        store: Store,
        jobs: JobManager,
        *,
        owner: str | None = None,
        lease_s: float = LEASE_S,
        clock: Callable[[], float] = time.time,
        compact_interval_s: float = 0.0,
        processed_images_keep_days: float | None = None,
    ) -> None:
        self.store, self.jobs = store, jobs
        self.owner = owner or new_id("sched")
        self.lease_s = lease_s
        self.clock = clock
        self.compact_interval_s = compact_interval_s
        #: the retention policy the compact jobs it queues apply (None: keep forever)
        self.compact_params = (
            {"processed_images_keep_days": processed_images_keep_days}
            if processed_images_keep_days
            else {}
        )

    def tick(self) -> list[str]:
        """Fire every due schedule (if this replica holds the lease); returns job ids."""
        if not self.store.locks.try_acquire(LEASE_NAME, self.owner, self.lease_s):
            return []
        now = self.clock()
        fired = []
        for doc in self.store.schedules.due(now):
            sid, slot = doc.id, float(doc.next_run_at or 0.0)
            try:
                following = next_run(doc.cron, doc.interval_s, now)
            except CronError as exc:  # validated on write; a bad document is skipped
                log.error("schedule %s: %s", sid, exc)
                continue
            if not self.store.schedules.claim(sid, slot, following, now):
                continue  # another replica fired this slot
            try:
                job_id = start_scheduled(
                    self.store, self.jobs, doc.kind, dict(doc.params),
                    job_id=f"s{sid}-{int(slot)}",
                )  # fmt: skip
            except ServiceError as exc:  # e.g. its map is gone: the slot is spent, say why
                log.error("schedule %s could not start its job: %s", sid, exc)
                self.store.schedules.record_job(sid, f"error: {exc}")
                continue
            self.store.schedules.record_job(sid, job_id)
            log.info("schedule %s fired job %s (%s)", sid, job_id, doc.kind)
            fired.append(job_id)
        if self.compact_interval_s > 0:  # retention: one job a slot (the id makes it so)
            slot = int(now // self.compact_interval_s)
            job_id = f"compact-{slot}"
            if not self.jobs.existing_ids([job_id]):
                self.jobs.enqueue(
                    JobKind.COMPACT.value, self.compact_params, job_id=job_id, priority=-1
                )
                fired.append(job_id)
        return fired

    def run(self, stop: threading.Event, poll_s: float = POLL_S) -> None:
        log.info("scheduler %s started", self.owner)
        try:
            while not stop.is_set():
                try:
                    self.tick()
                except Exception:  # the database may be briefly away; keep going
                    log.exception("scheduler tick failed")
                stop.wait(poll_s)
        finally:
            self.store.locks.release(LEASE_NAME, self.owner)
            log.info("scheduler %s stopped", self.owner)
