"""A job as read from the queue."""

from __future__ import annotations

from dataclasses import dataclass, field
from datetime import datetime
from typing import Any

from models.clock import from_ts
from models.jobs import JobError, JobProgress, JobPublic, JobState
from service.errors import ServiceError


class PermanentJobError(ServiceError):
    """A job failure that retrying cannot fix (bad stored data): dead-letter at once."""

    code = "permanent_job_error"


class JobDeferred(Exception):
    """Raised by a handler that cannot go on yet (another job must run first): the job goes
    back to the queue, due at ``run_at`` (None: now), and the attempt does not count; the
    worker then takes the queued job ``instead`` if it can (the one to run first)."""

    def __init__(
        self, reason: str, run_at: datetime | None = None, instead: str | None = None
    ) -> None:
        super().__init__(reason)
        self.run_at = run_at
        self.instead = instead


@dataclass(frozen=True)
class Job:
    id: str
    kind: str
    state: JobState
    params: dict[str, Any]
    priority: int
    attempts: int
    max_attempts: int
    created_at: datetime
    run_at: datetime
    lease_owner: str | None = None
    lease_expires_at: datetime | None = None
    started_at: datetime | None = None
    finished_at: datetime | None = None
    progress: dict[str, Any] | None = None
    error: str | None = None
    errors: list[dict[str, Any]] = field(default_factory=list)
    result: dict[str, Any] | None = None

    @classmethod
    def from_doc(cls, doc: dict[str, Any]) -> Job:
        def ts(key: str) -> datetime | None:
            value = doc.get(key)
            return from_ts(value) if value is not None else None

        return cls(
            id=doc["_id"],
            kind=doc["kind"],
            state=JobState(doc["state"]),
            params=dict(doc.get("params") or {}),
            priority=int(doc.get("priority", 0)),
            attempts=int(doc.get("attempts", 0)),
            max_attempts=int(doc.get("max_attempts", 1)),
            created_at=from_ts(doc["created_at"]),
            run_at=from_ts(doc["run_at"]),
            lease_owner=doc.get("lease_owner"),
            lease_expires_at=ts("lease_expires_at"),
            started_at=ts("started_at"),
            finished_at=ts("finished_at"),
            progress=doc.get("progress"),
            error=doc.get("error"),
            errors=list(doc.get("errors") or []),
            result=doc.get("result"),
        )

    def to_public(self) -> JobPublic:
        return JobPublic(
            job_id=self.id,
            kind=self.kind,
            state=self.state,
            params=self.params,
            priority=self.priority,
            attempts=self.attempts,
            max_attempts=self.max_attempts,
            created_at=self.created_at,
            run_at=self.run_at,
            started_at=self.started_at,
            finished_at=self.finished_at,
            progress=JobProgress(**self.progress) if self.progress else None,
            error=self.error,
            errors=[JobError(**e) for e in self.errors],
            result=self.result,
        )
