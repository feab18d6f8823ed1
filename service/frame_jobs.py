"""A frame and its processing job keep one truth: cancelling the job cancels the frame,
retrying or reprocessing re-queues both (issue 22: a cancelled job left its frame
``queued`` for ever, and nothing could process it again)."""

from __future__ import annotations

from models.frames import FrameState
from models.jobs import JobKind
from service.errors import Conflict, NotFound
from service.queue.jobs import Job
from service.queue.manager import JobManager
from service.store import Store

#: frames that ``reprocess`` queues again: their job will not run otherwise
REPROCESSABLE = (FrameState.CANCELLED, FrameState.FAILED)


def _frame_of(job: Job) -> str | None:
    return str(job.params["frame_id"]) if job.kind == JobKind.PROCESS_FRAME.value else None


def cancelled(store: Store, job: Job) -> None:
    """After ``job`` was cancelled: its frame, if it has one, is cancelled too."""
    frame_id = _frame_of(job)
    if frame_id is not None:
        store.frames.set_state(frame_id, FrameState.CANCELLED, only_from=FrameState.QUEUED)


def requeued(store: Store, job: Job) -> None:
    """After ``job`` was queued again: its frame waits for it again."""
    frame_id = _frame_of(job)
    if frame_id is not None:
        store.frames.set_state(frame_id, FrameState.QUEUED)


def reprocess(store: Store, jobs: JobManager, frame_id: str) -> Job:
    """Queue a cancelled or failed frame's job again (fresh attempts); 409 otherwise."""
    frame = store.frames.get(frame_id)
    if frame is None:
        raise NotFound(f"frame {frame_id!r} not found", field="frame_id")
    if frame.state not in REPROCESSABLE:
        raise Conflict(
            f"frame {frame_id} is {frame.state.value}: only cancelled or failed frames are "
            "processed again",
            field="frame_id",
        )
    job_id = frame.job_id
    assert job_id is not None  # only a skipped frame has none, and it is not reprocessable
    if not jobs.retry(job_id):
        jobs.enqueue(JobKind.PROCESS_FRAME.value, {"frame_id": frame_id}, job_id=job_id)
    job = jobs.get(job_id)
    assert job is not None
    requeued(store, job)
    return job
