"""``compact``: apply the retention policy (issue 23). The raw images of frames skipped near
a keyframe are dropped once their TTL (``OBJECTWORLD_SKIPPED_IMAGES_TTL_S``) has passed;
with ``processed_images_keep_days`` (``OBJECTWORLD_PROCESSED_IMAGES_KEEP_DAYS``) those of
processed frames too, once that old. A frame keeps its meta, pose and keyframe decision,
and its segments their crops, points and descriptors: no query answer came from the raw
images. Queued by the scheduler every ``OBJECTWORLD_COMPACT_INTERVAL_S``; idempotent, in
batches, safe to run twice at once."""

from __future__ import annotations

from collections.abc import Callable
from datetime import timedelta
from typing import Any

from models.clock import utcnow
from models.frames import FrameDoc
from service.queue.registry import JobContext

BATCH = 500


def run(ctx: JobContext, params: dict[str, Any]) -> dict[str, Any]:
    store = ctx.store
    now = utcnow()
    skipped = _drop(ctx, lambda: store.frames.images_due(now, limit=BATCH), "skipped")
    processed = (0, 0)
    if days := params.get("processed_images_keep_days"):
        cutoff = now - timedelta(days=float(days))
        processed = _drop(
            ctx, lambda: store.frames.processed_images_before(cutoff, limit=BATCH), "processed"
        )
    return {
        "frames": skipped[0] + processed[0],
        "processed_frames": processed[0],
        "image_bytes_dropped": skipped[1] + processed[1],
    }


def _drop(ctx: JobContext, due: Callable[[], list[FrameDoc]], kind: str) -> tuple[int, int]:
    """Drop the raw images of ``due()``'s frames, batch after batch: (frames, bytes)."""
    frames = freed = 0
    while batch := due():
        blobs = [b for f in batch for b in (f.color_blob, f.depth_blob) if b]
        ctx.store.blobs.delete_many(blobs)
        ctx.store.frames.mark_images_dropped([f.id for f in batch], utcnow())
        frames += len(batch)
        freed += sum(f.color.bytes + f.depth.bytes for f in batch)
        ctx.progress(0.5, f"{frames} {kind} frames")
    return frames, freed
