"""The ordered stages of ``process_frame``: a map's frames pass them in (stamp, id) order.

Three stages read state that earlier frames write: the plane update reads the map's planes,
the feature-map update its feature clusters, association the instance graph. Run in any
other order they give another world model (issue 23: with two workers about one demo run
in six numbered its classes differently), so a frame waits at each until every earlier
frame of its map has passed it or is finished; the rest (decoding, geometry, plane
observations, segments, descriptors, stored segments) runs in parallel across frames. The
result is the one a single worker gives taking the frames in stamp order, whatever the
number of workers. (Which frames are keyframes is decided at ingest, ``service.ingest``.)"""

from __future__ import annotations

import time
from datetime import timedelta

from models.clock import utcnow
from models.frames import FrameDoc
from models.jobs import JobState
from service.queue.jobs import JobDeferred
from service.queue.registry import JobContext

#: How long a frame waits for an earlier one that is running before it is deferred.
WAIT_S = 120.0
POLL_S = 0.05
#: A frame deferred after the wait is due again this much later.
RETRY_AFTER_S = 1.0

#: the stages: an earlier frame is past PLANES once its planes are marked done, past
#: FEATURES once it is in the feature map, past GRAPH once it is finished
PLANES = "planes"
FEATURES = "features"
GRAPH = "graph"


def wait_turn(ctx: JobContext, frame: FrameDoc, stage: str) -> float:
    """Return once every earlier frame of ``frame``'s map has passed ``stage`` (PLANES: its
    plane update; FEATURES: its feature-map update; GRAPH: everything, it is processed) or
    cannot. Returns the seconds waited.

    Waiting holds the job's slot, so it is bounded: when an earlier frame's job is not
    running (queued, or due later after a failure) the job is deferred (given back, the
    attempt not counted) and the worker takes the earliest such frame's job instead, or,
    when that one is not due yet, the job is due again just after it; after ``WAIT_S``
    of waiting for running ones the job is deferred too. Frames whose job is gone, done,
    dead or cancelled do not hold the others back (they are failed, cancelled or stuck:
    nothing would end the wait)."""
    start = time.monotonic()
    deadline = start + WAIT_S
    while True:
        earlier = ctx.store.frames.unfinished_before(
            frame.map_id, frame.stamp, frame.id, planes_pending=stage == PLANES,
            features_pending=stage == FEATURES,
        )  # fmt: skip
        if not earlier:
            return time.monotonic() - start
        states = ctx.jobs.states(sorted({f.job_id for f in earlier}))
        live = [
            (job_id, *states[job_id])  # (id, state, due at), oldest frame first
            for job_id in (f.job_id for f in earlier)
            if job_id in states and states[job_id][0] in (JobState.QUEUED, JobState.RUNNING)
        ]
        if not live:
            return time.monotonic() - start
        queued = [(job_id, due) for job_id, state, due in live if state == JobState.QUEUED]
        if queued:  # let this worker take the earliest of them first ...
            job_id, due = queued[0]
            later = due > utcnow()  # ... or, while it waits out a retry delay, wait too
            raise JobDeferred(
                f"frame {frame.id} waits for an earlier frame of map {frame.map_id} ({stage})",
                run_at=due + timedelta(milliseconds=1) if later else None,
                instead=None if later else job_id,
            )
        if time.monotonic() > deadline:
            raise JobDeferred(
                f"frame {frame.id} waited {WAIT_S:.0f} s for earlier frames ({stage})",
                run_at=utcnow() + timedelta(seconds=RETRY_AFTER_S),
            )
        time.sleep(POLL_S)
