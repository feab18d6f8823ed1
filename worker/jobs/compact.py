"""``compact``: apply the retention policy (issue 23). The raw images of frames skipped near
a keyframe are dropped once their TTL (``OBJECTWORLD_SKIPPED_IMAGES_TTL_S``) has passed;
the frame keeps its meta, pose and keyframe decision, and nothing any query answers came
from those images (a skipped frame has no segments). Queued by the scheduler every
``OBJECTWORLD_COMPACT_INTERVAL_S``; idempotent, in batches, safe to run twice at once."""

from __future__ import annotations

from typing import Any

from models.clock import utcnow
from service.queue.registry import JobContext

BATCH = 500


def run(ctx: JobContext, params: dict[str, Any]) -> dict[str, Any]:
    store = ctx.store
    now = utcnow()
    frames = 0
    freed = 0
    while batch := store.frames.images_due(now, limit=BATCH):
        store.blobs.delete_many([b for f in batch for b in (f.color_blob, f.depth_blob)])
        store.frames.mark_images_dropped([f.id for f in batch], utcnow())
        frames += len(batch)
        freed += sum(f.color.bytes + f.depth.bytes for f in batch)
        ctx.progress(0.5, f"{frames} frames")
    return {"frames": frames, "image_bytes_dropped": freed}
