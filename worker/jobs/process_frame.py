"""``process_frame``: decode the stored images, back-project to the map frame, store a summary.

This is the foundation's body (point count and map-frame bounding box); the discovery
pipeline replaces it. Idempotent: a processed frame is not processed again.
"""

from __future__ import annotations

from typing import Any

from models.common import Vec3
from models.frames import FrameDoc, FrameState, FrameSummary
from service.errors import NotFound
from service.images import decode_depth
from service.queue.jobs import Job, PermanentJobError
from service.queue.registry import JobContext
from service.store import Store
from service.store.util import utcnow
from worker.cloud import bounding_box, frame_cloud
from worker.geometry import pose_matrix


def load_frame(store: Store, frame_id: str) -> FrameDoc:
    frame = store.frames.get(frame_id)
    if frame is None:
        raise PermanentJobError(f"frame {frame_id} does not exist")
    return frame


def load_blob(store: Store, blob_id: str) -> bytes:
    """A stored image; its loss is permanent (retrying cannot bring it back)."""
    try:
        return store.blobs.get(blob_id)
    except NotFound as exc:
        raise PermanentJobError(str(exc)) from exc


def run(ctx: JobContext, params: dict[str, Any]) -> dict[str, Any]:
    frame = load_frame(ctx.store, str(params["frame_id"]))
    if frame.state == FrameState.PROCESSED and frame.summary is not None:
        return {"frame_id": frame.id, "skipped": "already processed"}
    ctx.store.frames.set_state(frame.id, FrameState.PROCESSING)
    depth = decode_depth(load_blob(ctx.store, frame.depth_blob))
    intr = frame.intrinsics
    cloud = frame_cloud(
        depth,
        frame.depth_scale,
        (intr.fx, intr.fy, intr.cx, intr.cy),
        pose_matrix(frame.pose.position.as_tuple(), frame.pose.orientation.as_tuple()),
    )
    box = bounding_box(cloud.points)
    summary = FrameSummary(
        point_count=cloud.size,
        bbox_min=Vec3(x=box[0][0], y=box[0][1], z=box[0][2]) if box else None,
        bbox_max=Vec3(x=box[1][0], y=box[1][1], z=box[1][2]) if box else None,
    )
    processed_at = utcnow()
    ctx.store.frames.mark_processed(frame.id, summary, processed_at=processed_at)
    latency = (processed_at - frame.received_at).total_seconds()
    ctx.store.stats.observe("frame_latency", max(latency, 0.0))
    return {"frame_id": frame.id, "point_count": cloud.size}


def on_dead(store: Store, job: Job) -> None:
    """A dead-lettered frame is marked failed with the job's last error."""
    frame_id = job.params.get("frame_id")
    if frame_id:
        store.frames.mark_failed(str(frame_id), job.error or "processing failed")
