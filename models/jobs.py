"""Job queue: states, kinds and the public view of a job."""

from __future__ import annotations

from datetime import datetime
from enum import StrEnum
from typing import Any

from pydantic import BaseModel, Field


class JobState(StrEnum):
    QUEUED = "queued"
    RUNNING = "running"
    DONE = "done"
    DEAD = "dead"  # dead-lettered: attempts exhausted or a permanent error
    CANCELLED = "cancelled"


class JobKind(StrEnum):
    """Job kinds known to the service; the worker registers a handler for each."""

    PROCESS_FRAME = "process_frame"
    RECLUSTER = "recluster"
    ACTIVATE = "activate"  # make a computed clustering version the live graph
    SWEEP = "sweep"
    COMPACT = "compact"
    BACKTRACK = "backtrack"  # cut what disappeared out of the frames that saw it


class JobProgress(BaseModel):
    fraction: float = Field(ge=0.0, le=1.0)
    stage: str = ""


class JobError(BaseModel):
    attempt: int
    at: datetime
    message: str


class JobPublic(BaseModel):
    """``GET /v1/jobs/{id}``."""

    job_id: str
    kind: str
    state: JobState
    params: dict[str, Any]
    priority: int
    attempts: int
    max_attempts: int
    created_at: datetime
    run_at: datetime
    started_at: datetime | None = None
    finished_at: datetime | None = None
    progress: JobProgress | None = None
    error: str | None = None
    errors: list[JobError] = Field(default_factory=list)
    result: dict[str, Any] | None = None
