"""``/v1/jobs``: job state and progress; retry and cancel."""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, Query

from api.deps import Admin, JobsDep, Operator, StoreDep
from api.pagination import CursorQuery, LimitQuery, next_cursor
from models.common import ErrorResponse, Page
from models.jobs import JobPublic, JobState
from service import frame_jobs
from service.errors import Conflict, NotFound

router = APIRouter(prefix="/v1/jobs", tags=["jobs"])
_ERRORS: dict[int | str, dict[str, Any]] = {
    s: {"model": ErrorResponse} for s in (401, 403, 404, 409)
}


@router.get("", response_model=Page[JobPublic])
def list_jobs(
    jobs: JobsDep,
    _: Operator,
    state: JobState | None = None,
    kind: Annotated[str | None, Query(max_length=64)] = None,
    limit: LimitQuery = 50,
    cursor: CursorQuery = None,
) -> Page[JobPublic]:
    found = jobs.page(state=state, kind=kind, limit=limit, after=cursor or None)
    return Page[JobPublic](
        data=[j.to_public() for j in found],
        count=len(found),
        next_cursor=next_cursor([j.id for j in found], limit),
    )


@router.get("/counts", response_model=dict[str, int], responses=_ERRORS)
def job_counts(jobs: JobsDep, _: Operator) -> dict[str, int]:
    """Jobs by state, read now (``/metrics`` may be a few seconds old)."""
    return jobs.count_by_state()


@router.get("/{job_id}", response_model=JobPublic, responses=_ERRORS)
def get_job(job_id: str, jobs: JobsDep, _: Operator) -> JobPublic:
    """State, attempts, errors and progress (fraction + stage) of one job."""
    job = jobs.get(job_id)
    if job is None:
        raise NotFound(f"job {job_id!r} not found", field="job_id")
    return job.to_public()


@router.post("/{job_id}/retry", response_model=JobPublic, responses=_ERRORS)
def retry_job(job_id: str, jobs: JobsDep, store: StoreDep, _: Admin) -> JobPublic:
    """Re-queue a dead-lettered or cancelled job with fresh attempts (its frame, if it
    has one, is queued again)."""
    if not jobs.retry(job_id):
        _missing_or_conflict(jobs, job_id, "only dead or cancelled jobs can be retried")
    job = jobs.get(job_id)
    assert job is not None
    frame_jobs.requeued(store, job)
    return job.to_public()


@router.post("/{job_id}/cancel", response_model=JobPublic, responses=_ERRORS)
def cancel_job(job_id: str, jobs: JobsDep, store: StoreDep, _: Operator) -> JobPublic:
    """Cancel a job that has not started (its frame, if it has one, is cancelled too)."""
    if not jobs.cancel(job_id):
        _missing_or_conflict(jobs, job_id, "only queued jobs can be cancelled")
    job = jobs.get(job_id)
    assert job is not None
    frame_jobs.cancelled(store, job)
    return job.to_public()


def _missing_or_conflict(jobs: JobsDep, job_id: str, message: str) -> None:
    job = jobs.get(job_id)
    if job is None:
        raise NotFound(f"job {job_id!r} not found", field="job_id")
    raise Conflict(f"job {job_id} is {job.state.value}: {message}", field="job_id")
