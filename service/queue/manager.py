"""JobManager: every queue operation (enqueue, claim, heartbeat, finish, retry, dead-letter,
recover stalled) over the ``jobs`` collection, plus worker registration in ``workers``."""

from __future__ import annotations

import logging
from collections.abc import Callable, Iterable
from datetime import datetime
from typing import Any

from pymongo import ReturnDocument
from pymongo.database import Database
from pymongo.errors import DuplicateKeyError

from models.clock import from_ts, new_id, ts, utcnow
from models.jobs import JobState
from service.queue.jobs import Job

log = logging.getLogger(__name__)

#: Default lease of a claimed job; a worker that stops heart-beating loses it after this.
LEASE_S = 30.0
#: Keep at most this many error entries per job.
MAX_ERRORS_KEPT = 20
#: Longest error text stored (tracebacks are cut from the front).
MAX_ERROR_CHARS = 4000


def worker_id_prefix(host: str, pid: int) -> str:
    """How the ids of a worker process's job slots begin: its host and process id, so
    that whoever sees the process exit can find the jobs it held (``expire_leases``)."""
    return f"{host}-{pid}-"


class JobManager:
    """Owns the queue. A claim is one atomic ``find_one_and_update``."""

    def __init__(
        self,
        db: Database[dict[str, Any]],
        *,
        lease_s: float = LEASE_S,
        default_max_attempts: int = 5,
        clock: Callable[[], datetime] = utcnow,
    ) -> None:
        self._jobs = db["jobs"]
        self._workers = db["workers"]
        self.lease_s = lease_s
        self.default_max_attempts = default_max_attempts
        self._clock = clock

    # -- producing ---------------------------------------------------------------------------
    def enqueue(
        self,
        kind: str,
        params: dict[str, Any] | None = None,
        *,
        job_id: str | None = None,
        priority: int = 0,
        run_at: datetime | None = None,
        max_attempts: int | None = None,
    ) -> Job:
        """Queue a job. With ``job_id`` it is idempotent: an existing job is returned as is."""
        now = ts(self._clock())
        doc = {
            "_id": job_id or new_id("j"),
            "kind": kind,
            "state": JobState.QUEUED.value,
            "params": params or {},
            "priority": priority,
            "attempts": 0,
            "max_attempts": max_attempts or self.default_max_attempts,
            "created_at": now,
            "updated_at": now,
            "run_at": ts(run_at) if run_at else now,
            "lease_owner": None,
            "lease_expires_at": None,
            "errors": [],
        }
        try:
            self._jobs.insert_one(doc)
        except DuplicateKeyError:
            existing = self.get(str(doc["_id"]))
            assert existing is not None
            return existing
        log.debug("enqueued", extra={"action": "enqueue", "job_id": doc["_id"], "kind": kind})
        return Job.from_doc(doc)

    def get(self, job_id: str) -> Job | None:
        doc = self._jobs.find_one({"_id": job_id})
        return Job.from_doc(doc) if doc else None

    def existing_ids(self, job_ids: list[str]) -> set[str]:
        """Which of ``job_ids`` exist."""
        if not job_ids:
            return set()
        return {d["_id"] for d in self._jobs.find({"_id": {"$in": job_ids}}, {"_id": 1})}

    # -- consuming ---------------------------------------------------------------------------
    def claim(self, worker_id: str, kinds: Iterable[str]) -> Job | None:
        """Take the best due job: queued and due, highest priority, then due the longest
        (a job given back for later, ``release(run_at=...)``, goes behind those due before
        it), then oldest."""
        query = {"kind": {"$in": list(kinds)}}
        return self._take(
            query, worker_id, sort=[("priority", -1), ("run_at", 1), ("created_at", 1)]
        )

    def claim_id(self, job_id: str, worker_id: str) -> Job | None:
        """Take this job if it is queued and due (None otherwise)."""
        return self._take({"_id": job_id}, worker_id)

    def _take(
        self, query: dict[str, Any], worker_id: str, *, sort: list[tuple[str, int]] | None = None
    ) -> Job | None:
        now = ts(self._clock())
        doc = self._jobs.find_one_and_update(
            {"state": JobState.QUEUED.value, "run_at": {"$lte": now}, **query},
            {
                "$set": {
                    "state": JobState.RUNNING.value,
                    "lease_owner": worker_id,
                    "lease_expires_at": now + self.lease_s,
                    "heartbeat_at": now,
                    "started_at": now,
                    "updated_at": now,
                },
                "$inc": {"attempts": 1},
            },
            sort=sort,
            return_document=ReturnDocument.AFTER,
        )
        return Job.from_doc(doc) if doc else None

    def _owned(self, job_id: str, worker_id: str) -> dict[str, Any]:
        return {"_id": job_id, "state": JobState.RUNNING.value, "lease_owner": worker_id}

    def heartbeat(self, job_id: str, worker_id: str) -> bool:
        """Extend the lease; False means the lease was lost (the job was recovered)."""
        now = ts(self._clock())
        result = self._jobs.update_one(
            self._owned(job_id, worker_id),
            {
                "$set": {
                    "lease_expires_at": now + self.lease_s,
                    "heartbeat_at": now,
                }
            },
        )
        return result.matched_count == 1

    def report_progress(self, job_id: str, worker_id: str, fraction: float, stage: str) -> bool:
        fraction = min(max(float(fraction), 0.0), 1.0)
        result = self._jobs.update_one(
            self._owned(job_id, worker_id),
            {"$set": {"progress": {"fraction": fraction, "stage": stage}}},
        )
        return result.matched_count == 1

    def finish(self, job_id: str, worker_id: str, result: dict[str, Any] | None = None) -> bool:
        """Mark done; False if this worker no longer owns the job (its result is dropped)."""
        now = ts(self._clock())
        res = self._jobs.update_one(
            self._owned(job_id, worker_id),
            {
                "$set": {
                    "state": JobState.DONE.value,
                    "finished_at": now,
                    "updated_at": now,
                    "result": result or {},
                    "lease_owner": None,
                    "lease_expires_at": None,
                    "progress": {"fraction": 1.0, "stage": "done"},
                }
            },
        )
        return res.matched_count == 1

    def _error_entries(self, job: Job, now: float, message: str) -> list[dict[str, Any]]:
        """The job's error list with one more entry. Written whole with ``$set``: nx-27017
        0.8.1 stores a sub-document pushed with ``$push`` as a JSON string."""
        kept = list(job.errors)
        kept.append({"attempt": job.attempts, "at": now, "message": message})
        return kept[-MAX_ERRORS_KEPT:]

    def fail(
        self, job: Job, worker_id: str, message: str, *, retry_at: datetime | None
    ) -> JobState | None:
        """Record a failed attempt: re-queue at ``retry_at`` or dead-letter (``retry_at`` None).

        Returns the new state, or None if the worker had lost the job."""
        now = ts(self._clock())
        state = JobState.QUEUED if retry_at is not None else JobState.DEAD
        message = message[-MAX_ERROR_CHARS:]
        update: dict[str, Any] = {
            "$set": {
                "state": state.value,
                "error": message,
                "errors": self._error_entries(job, now, message),
                "updated_at": now,
                "lease_owner": None,
                "lease_expires_at": None,
                **({"run_at": ts(retry_at)} if retry_at else {"finished_at": now}),
            }
        }
        res = self._jobs.update_one(self._owned(job.id, worker_id), update)
        return state if res.matched_count == 1 else None

    def release(self, job_id: str, worker_id: str, *, run_at: datetime | None = None) -> bool:
        """Give a job back unfinished (worker shutting down, or the job deferred itself),
        due again at ``run_at`` (None: now); the attempt does not count."""
        now = ts(self._clock())
        res = self._jobs.update_one(
            self._owned(job_id, worker_id),
            {
                "$set": {
                    "state": JobState.QUEUED.value,
                    "run_at": max(ts(run_at), now) if run_at else now,
                    "updated_at": now,
                    "lease_owner": None,
                    "lease_expires_at": None,
                },
                "$inc": {"attempts": -1},
            },
        )
        return res.matched_count == 1

    def states(self, job_ids: list[str]) -> dict[str, tuple[JobState, datetime]]:
        """{job id: (state, due at)} of the jobs that exist among ``job_ids``."""
        if not job_ids:
            return {}
        found = self._jobs.find({"_id": {"$in": job_ids}}, {"state": 1, "run_at": 1})
        return {d["_id"]: (JobState(d["state"]), from_ts(d["run_at"])) for d in found}

    def expire_leases(self, owner_prefix: str) -> int:
        """End now the leases of the running jobs whose owner's id starts with
        ``owner_prefix`` (a worker process seen to exit: ``host-pid-``), so that the next
        ``recover_stalled`` re-queues them instead of waiting out the lease."""
        past = ts(self._clock()) - 1.0  # already over for ``recover_stalled``
        running = self._jobs.find({"state": JobState.RUNNING.value}, {"lease_owner": 1})
        owners = {d.get("lease_owner") for d in running}
        expired = 0
        for owner in sorted(o for o in owners if o and str(o).startswith(owner_prefix)):
            res = self._jobs.update_many(
                {"state": JobState.RUNNING.value, "lease_owner": owner},
                {"$set": {"lease_expires_at": past}},
            )
            expired += res.modified_count
        return expired

    def recover_stalled(self, *, limit: int = 100) -> list[Job]:
        """Re-queue running jobs whose lease expired (their worker died); dead-letter those
        that used up their attempts. Returns the jobs recovered, in their new state."""
        now = ts(self._clock())
        recovered: list[Job] = []
        stale = self._jobs.find(
            {"state": JobState.RUNNING.value, "lease_expires_at": {"$lt": now}}
        ).limit(limit)
        for doc in list(stale):
            job = Job.from_doc(doc)
            message = f"lease expired: worker {job.lease_owner} stopped heart-beating"
            dead = job.attempts >= job.max_attempts
            new_state = JobState.DEAD if dead else JobState.QUEUED
            updated = self._jobs.find_one_and_update(
                {
                    "_id": job.id,
                    "state": JobState.RUNNING.value,
                    "lease_owner": job.lease_owner,
                    "lease_expires_at": {"$lt": now},
                },
                {
                    "$set": {
                        "state": new_state.value,
                        "error": message,
                        "errors": self._error_entries(job, now, message),
                        "updated_at": now,
                        "lease_owner": None,
                        "lease_expires_at": None,
                        **({"finished_at": now} if dead else {"run_at": now}),
                    }
                },
                return_document=ReturnDocument.AFTER,
            )
            if updated is not None:
                log.warning(
                    message,
                    extra={"action": "recover", "job_id": job.id, "state": new_state.value},
                )
                recovered.append(Job.from_doc(updated))
        return recovered

    # -- operator actions --------------------------------------------------------------------
    def retry(self, job_id: str) -> bool:
        """Re-queue a dead or cancelled job with a fresh set of attempts."""
        now = ts(self._clock())
        res = self._jobs.update_one(
            {"_id": job_id, "state": {"$in": [JobState.DEAD.value, JobState.CANCELLED.value]}},
            {
                "$set": {
                    "state": JobState.QUEUED.value,
                    "attempts": 0,
                    "run_at": now,
                    "updated_at": now,
                    "finished_at": None,
                }
            },
        )
        return res.modified_count == 1

    def cancel(self, job_id: str) -> bool:
        now = ts(self._clock())
        res = self._jobs.update_one(
            {"_id": job_id, "state": JobState.QUEUED.value},
            {"$set": {"state": JobState.CANCELLED.value, "updated_at": now, "finished_at": now}},
        )
        return res.modified_count == 1

    # -- reading -----------------------------------------------------------------------------
    def _ids_in(self, state: JobState) -> int:
        """Jobs in one state, by its index. Not count_documents: nx-27017 counts by scanning
        the collection (2.3 s at 50,000 documents); the states counted this way stay small."""
        return len(list(self._jobs.find({"state": state.value}, {"_id": 1})))

    def count_by_state(self) -> dict[str, int]:
        """Jobs per state; ``done``, the one state that grows without bound, is the rest."""
        counts = {s.value: self._ids_in(s) for s in JobState if s != JobState.DONE}
        counts[JobState.DONE.value] = max(
            self._jobs.estimated_document_count() - sum(counts.values()), 0
        )
        return counts

    def count_queued(self) -> int:
        return self._ids_in(JobState.QUEUED)

    def count_unfinished(self) -> int:
        return self._ids_in(JobState.QUEUED) + self._ids_in(JobState.RUNNING)

    def page(
        self,
        *,
        state: JobState | None = None,
        kind: str | None = None,
        limit: int = 50,
        after: str | None = None,
    ) -> list[Job]:
        query: dict[str, Any] = {}
        if state is not None:
            query["state"] = state.value
        if kind is not None:
            query["kind"] = kind
        if after is not None:
            query["_id"] = {"$gt": after}
        return [Job.from_doc(d) for d in self._jobs.find(query).sort("_id", 1).limit(limit)]

    # -- workers -----------------------------------------------------------------------------
    def register_worker(self, worker_id: str, info: dict[str, Any]) -> None:
        now = ts(self._clock())
        self._workers.update_one(
            {"_id": worker_id},
            {"$set": {**info, "started_at": now, "heartbeat_at": now, "current_job": None}},
            upsert=True,
        )

    def worker_heartbeat(self, worker_id: str, current_job: str | None) -> None:
        self._workers.update_one(
            {"_id": worker_id},
            {"$set": {"heartbeat_at": ts(self._clock()), "current_job": current_job}},
        )

    def unregister_worker(self, worker_id: str) -> None:
        self._workers.delete_one({"_id": worker_id})

    def live_workers(self, within_s: float) -> list[dict[str, Any]]:
        cutoff = ts(self._clock()) - within_s
        return list(self._workers.find({"heartbeat_at": {"$gte": cutoff}}))
