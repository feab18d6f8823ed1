"""Frame ingest: strict validation of the whole frame contract before any write, then one
idempotent store-and-enqueue keyed by the robot's own frame_id (unique per robot)."""

from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
import threading
import time
from datetime import timedelta
from typing import Any

import numpy as np
from pydantic import ValidationError

from models.clock import new_id, utcnow
from models.depth_grid import depth_grid
from models.frames import (
    FrameAccepted,
    FrameDoc,
    FrameMeta,
    FrameState,
    ImageInfo,
    KeyframeDecision,
    scoped_frame_id,
)
from models.jobs import JobKind
from models.poses import pose_matrix
from models.world import MapSettings
from service import frame_jobs, keyframe_rule
from service.errors import AlreadyExists, Conflict, PermissionDenied, QueueFull, ValidationFailed
from service.images import check_color, decode_depth
from service.keyframe_rule import KEYFRAME_GRID_SHAPE
from service.queue.manager import JobManager
from service.settings import Settings
from service.store import Store
from service.store.frames import SKIPPED_COUNTER
from service.store.keys import ApiKeyDoc

log = logging.getLogger(__name__)

#: How long a queue-length reading is reused before counting again.
QUEUE_COUNT_TTL_S = 0.5
#: How long a map's settings are reused before reading them again.
SETTINGS_TTL_S = 2.0
#: A queued frame whose job is still missing after this long lost its enqueue (the API died
#: between the two writes): repair it.
REPAIR_AFTER_S = 30.0


def field_of(loc: tuple[Any, ...], prefix: str = "meta") -> str:
    return ".".join([prefix, *(str(part) for part in loc)]) if loc else prefix


def parse_meta(raw: bytes | str) -> FrameMeta:
    """JSON text -> FrameMeta; every error names its field as ``meta.<path>``."""
    try:
        data = json.loads(raw)
    except (ValueError, UnicodeDecodeError) as exc:
        raise ValidationFailed(f"meta is not valid JSON: {exc}", field="meta") from exc
    if not isinstance(data, dict):
        raise ValidationFailed("meta must be a JSON object", field="meta")
    try:
        return FrameMeta.model_validate(data)
    except ValidationError as exc:
        errors = [
            {"field": field_of(tuple(e["loc"])), "message": str(e["msg"])} for e in exc.errors()
        ]
        first = errors[0]
        raise ValidationFailed(
            f"{first['field']}: {first['message']}", field=first["field"], errors=errors
        ) from exc


def content_hash(meta: FrameMeta, color_sha256: str, depth_sha256: str) -> str:
    """Identity of a frame's content (meta and both images), for idempotent repeats."""
    canonical = json.dumps(meta.model_dump(mode="json"), sort_keys=True, separators=(",", ":"))
    digest = hashlib.sha256(canonical.encode())
    digest.update(bytes.fromhex(color_sha256))
    digest.update(bytes.fromhex(depth_sha256))
    return digest.hexdigest()


class IngestService:
    """Validates and stores frames; one per API process (caches queue length and registry)."""

    def __init__(self, store: Store, jobs: JobManager, settings: Settings) -> None:
        self.store = store
        self.jobs = jobs
        self.settings = settings
        self._lock = threading.Lock()
        self._queued = 0
        self._queued_at = 0.0
        self._known: set[tuple[str, str]] = set()
        self._decodes = threading.BoundedSemaphore(settings.max_decodes)
        self._settings: dict[str, tuple[float, MapSettings]] = {}
        self._robot_locks: dict[tuple[str, str], threading.Lock] = {}
        #: keyframes decided but not yet stored, by (robot, map): the next frames compare
        #: with them meanwhile
        self._pending: dict[tuple[str, str], list[keyframe_rule.View]] = {}
        self.accepted_total = 0

    def ingest(
        self, *, meta_raw: bytes | str, color: bytes, depth: bytes, key: ApiKeyDoc
    ) -> FrameAccepted:
        meta = parse_meta(meta_raw)
        if key.robot_id is not None and meta.robot_id != key.robot_id:
            raise PermissionDenied(
                f"this key may only post frames for robot {key.robot_id!r}", field="meta.robot_id"
            )
        limit = self.settings.max_image_pixels
        with self._decodes:  # a few frames decoded at a time: the API's memory stays bounded
            color_hw, color_fmt = check_color(color, max_pixels=limit)  # the worker decodes it
            depth_img = decode_depth(depth, max_pixels=limit)
        self._check_sizes(meta, color_hw, depth_img.shape[:2])
        height, width = depth_img.shape
        color_info = _info(color, color_fmt, width, height)
        depth_info = _info(depth, "png", width, height)
        digest = content_hash(meta, color_info.sha256, depth_info.sha256)

        frame_id = new_id("f")
        if meta.frame_id is not None:  # frame ids are the robot's own: unique per robot
            mine, taken = self.store.frames.for_new_frame(meta.robot_id, meta.frame_id)
            if mine is not None:
                return self._repeat(mine, digest)
            # the robot's own id, unless another robot's frame has it as its service id
            free = taken is None
            frame_id = meta.frame_id if free else scoped_frame_id(meta.frame_id, meta.robot_id)
        decision, keyframe = self._keyframe(frame_id, meta, depth_img)  # + the queue check
        try:
            return self._store(meta, frame_id, digest, color, depth, color_info, depth_info,
                               color_fmt, decision, keyframe)  # fmt: skip
        finally:
            if keyframe is not None:  # stored, or failed: either way no longer pending
                with self._robot_lock(meta.robot_id, meta.map_id):
                    waiting = self._pending[(meta.robot_id, meta.map_id)]
                    waiting[:] = [k for k in waiting if k is not keyframe]  # by identity

    def _store(
        self,
        meta: FrameMeta,
        frame_id: str,
        digest: str,
        color: bytes,
        depth: bytes,
        color_info: ImageInfo,
        depth_info: ImageInfo,
        color_fmt: str,
        decision: KeyframeDecision | None,
        keyframe: keyframe_rule.View | None,
    ) -> FrameAccepted:
        """Write the images and the frame, record its keyframe, queue its job."""
        skipped = decision is not None and not decision.processed
        keep = not skipped or self.settings.skipped_images_ttl_s > 0  # 0: never written
        color_blob = depth_blob = ""
        if keep:
            color_blob = self.store.blobs.put(
                color, content_type=f"image/{color_fmt}", sha256=color_info.sha256
            )
            depth_blob = self.store.blobs.put(
                depth, content_type="image/png", sha256=depth_info.sha256
            )
        doc = FrameDoc(
            _id=frame_id,
            robot_id=meta.robot_id,
            client_frame_id=meta.frame_id or frame_id,
            map_id=meta.map_id,
            stamp=meta.stamp,
            received_at=utcnow(),
            intrinsics=meta.intrinsics,
            depth_scale=meta.depth_scale,
            pose=meta.pose,
            pose_covariance=meta.pose_covariance,
            color=color_info,
            depth=depth_info,
            color_blob=color_blob,
            depth_blob=depth_blob,
            content_hash=digest,
            job_id=None if skipped else new_id("j"),
            state=FrameState.SKIPPED if skipped else FrameState.QUEUED,
            processed_at=utcnow() if skipped else None,
            keyframe=decision,
            images_until=(
                utcnow() + timedelta(seconds=self.settings.skipped_images_ttl_s)
                if skipped and keep
                else None
            ),
            images_dropped_at=None if keep else utcnow(),
        )
        try:
            self._insert(doc, meta)
        except AlreadyExists:  # a concurrent request of this robot with this frame_id won
            for blob in (color_blob, depth_blob):
                if blob:
                    self.store.blobs.delete(blob)
            existing = self.store.frames.by_robot(meta.robot_id, doc.client_frame_id or "")
            if existing is None:
                raise
            return self._repeat(existing, digest)
        if keyframe is not None:  # recorded once stored: a failed POST sent again is no repeat
            with self._robot_lock(meta.robot_id, meta.map_id):
                if keyframe.frame_id != doc.id:  # scoped meanwhile (``_insert``)
                    keyframe = dataclasses.replace(keyframe, frame_id=doc.id)
                self.store.keyframes.put(meta.map_id, meta.robot_id, keyframe)
        if skipped:
            self.store.counters.next(SKIPPED_COUNTER)
        else:
            self._enqueue(doc)
        self._touch(meta.robot_id, meta.map_id)
        with self._lock:
            self._queued += 0 if skipped else 1
            self.accepted_total += 1
        log.debug("frame accepted", extra={"action": "ingest", "frame_id": doc.id})
        return FrameAccepted(
            frame_id=doc.id,
            client_frame_id=doc.client_frame_id,
            job_id=doc.job_id,
            state=doc.state,
            keyframe=decision,
        )

    def _insert(self, doc: FrameDoc, meta: FrameMeta) -> None:
        """Insert ``doc``; when another robot's frame took its id meanwhile, under the
        scoped id (AlreadyExists: this robot's own id is taken, a repeat)."""
        try:
            self.store.frames.insert(doc)
            return
        except AlreadyExists:
            taken = self.store.frames.get(doc.id)
            if meta.frame_id is None or taken is None or taken.robot_id == meta.robot_id:
                raise
        doc.id = scoped_frame_id(meta.frame_id, meta.robot_id)
        self.store.frames.insert(doc)

    def _keyframe(
        self, frame_id: str, meta: FrameMeta, depth: np.ndarray
    ) -> tuple[KeyframeDecision | None, keyframe_rule.View | None]:
        """Whether the frame is a keyframe of its robot in its map (``service.keyframe_rule``),
        against the robot's keyframe before it in time, and what to record for it once the
        frame is stored; (None, None): the map processes every frame. A frame that will be
        queued is refused here when the queue is full. Two frames of one robot decided at
        once may both become keyframes (one more processed frame, never one lost)."""
        settings = self._map_settings(meta.map_id)
        if settings.keyframes != "auto":
            self._check_queue()
            return None, None
        intr = meta.intrinsics
        grid = depth_grid(
            depth.astype(np.float32) / np.float32(meta.depth_scale), KEYFRAME_GRID_SHAPE
        )
        pose = pose_matrix(meta.pose.position.as_tuple(), meta.pose.orientation.as_tuple())
        here = keyframe_rule.View(
            frame_id,
            pose,
            (intr.fx, intr.fy, intr.cx, intr.cy, intr.width, intr.height),
            grid,
            meta.stamp.timestamp(),
        )
        rule = keyframe_rule.KeyframeRule(
            distance_m=settings.keyframe_distance_m,
            angle_deg=settings.keyframe_angle_deg,
            interval_s=settings.keyframe_interval_s,
            depth_share=settings.keyframe_depth_share,
        )
        robot = (meta.robot_id, meta.map_id)
        with self._robot_lock(*robot):
            before = self.store.keyframes.last(meta.map_id, meta.robot_id, here.stamp)
            # ... or one of this process's keyframes not stored yet, if it is later
            pending = [k for k in self._pending.get(robot, []) if k.stamp <= here.stamp]
            if pending and (before is None or max(k.stamp for k in pending) > before.stamp):
                before = max(pending, key=lambda k: k.stamp)
            decision = keyframe_rule.decide(here, before, rule)
            stored = None
            if decision.processed:
                self._check_queue()
                stored = here
                self._pending.setdefault(robot, []).append(here)
        return decision, stored

    def _map_settings(self, map_id: str) -> MapSettings:
        """A map's settings, read again after SETTINGS_TTL_S."""
        now = time.monotonic()
        with self._lock:
            cached = self._settings.get(map_id)
        if cached is not None and now - cached[0] < SETTINGS_TTL_S:
            return cached[1]
        settings = self.store.maps.settings(map_id)
        with self._lock:
            self._settings[map_id] = (now, settings)
        return settings

    def _robot_lock(self, robot_id: str, map_id: str) -> threading.Lock:
        with self._lock:
            return self._robot_locks.setdefault((robot_id, map_id), threading.Lock())

    def _check_sizes(
        self, meta: FrameMeta, color_hw: tuple[int, ...], depth_hw: tuple[int, ...]
    ) -> None:
        if color_hw != depth_hw:
            raise ValidationFailed(
                f"depth is {depth_hw[1]}x{depth_hw[0]} but color is {color_hw[1]}x{color_hw[0]}",
                field="depth",
            )
        intr = meta.intrinsics
        if (intr.width, intr.height) != (depth_hw[1], depth_hw[0]):
            raise ValidationFailed(
                f"intrinsics say {intr.width}x{intr.height} but the images are "
                f"{depth_hw[1]}x{depth_hw[0]}",
                field="meta.intrinsics.width",
            )

    def _repeat(self, existing: FrameDoc, digest: str) -> FrameAccepted:
        if existing.content_hash != digest:
            raise Conflict(
                f"frame_id {existing.id!r} was already used for different content",
                field="meta.frame_id",
            )
        if existing.state == FrameState.QUEUED:
            self._enqueue(existing)  # idempotent; heals a frame whose enqueue was lost
        elif existing.state == FrameState.CANCELLED:  # sent again: wanted after all
            frame_jobs.reprocess(self.store, self.jobs, existing.id)
            existing = self.store.frames.get(existing.id) or existing
        return FrameAccepted(
            frame_id=existing.id,
            client_frame_id=existing.client_frame_id,
            job_id=existing.job_id,
            state=existing.state,
            keyframe=existing.keyframe,
        )

    def _enqueue(self, doc: FrameDoc) -> None:
        self.jobs.enqueue(
            JobKind.PROCESS_FRAME.value,
            {"frame_id": doc.id},
            job_id=doc.job_id,
            max_attempts=self.settings.job_max_attempts,
        )

    def _check_queue(self) -> None:
        now = time.monotonic()
        with self._lock:
            stale = now - self._queued_at > QUEUE_COUNT_TTL_S
        if stale:
            count = self.jobs.count_queued()
            with self._lock:
                self._queued, self._queued_at = count, now
        if self._queued >= self.settings.max_queue_length:
            raise QueueFull(
                f"{self._queued} jobs queued (limit {self.settings.max_queue_length})",
                retry_after_s=self.settings.queue_retry_after_s,
            )

    def _touch(self, robot_id: str, map_id: str) -> None:
        if (robot_id, map_id) in self._known:
            return
        self.store.registry.touch_robot(robot_id)
        self.store.maps.touch(map_id)
        self._known.add((robot_id, map_id))


def _info(data: bytes, fmt: str, width: int, height: int) -> ImageInfo:
    return ImageInfo(
        format=fmt,
        bytes=len(data),
        sha256=hashlib.sha256(data).hexdigest(),
        width=width,
        height=height,
    )


def repair_unqueued(store: Store, jobs: JobManager, *, older_than_s: float = REPAIR_AFTER_S) -> int:
    """Enqueue queued frames that have no job (API killed between frame and job insert).

    The frame insert is the commit point of an ingest; its job follows in the next write.
    """
    cutoff = utcnow() - timedelta(seconds=older_than_s)
    waiting = store.frames.queued_job_ids(received_before=cutoff)
    missing = set(waiting) - jobs.existing_ids(list(waiting))
    for job_id in sorted(missing):
        frame_id = waiting[job_id]
        jobs.enqueue(JobKind.PROCESS_FRAME.value, {"frame_id": frame_id}, job_id=job_id)
        log.warning("re-queued frame %s", frame_id, extra={"action": "repair", "job_id": job_id})
    return len(missing)
