"""``process_frame``: the discovery pipeline of Mason 2014 for one stored frame.

decode -> map-frame geometry -> plane observations -> global plane state (under the map's
plane lock) -> segments -> descriptors -> stored segments -> feature map (Mason 2012) ->
association + graph (under the map lock) -> frame summary. The plane update, the feature
map and association take a map's frames in stamp order (``frame_order``); the stages
between them run beside another frame's.
Idempotent: a processed frame is skipped; a re-run after a crash rewrites the same segment
documents and does not attach a segment twice.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import asdict
from typing import Any

import cv2
import numpy as np

from models.clock import utcnow
from models.common import Vec3
from models.depth_grid import depth_grid
from models.frames import FrameDoc, FrameState, FrameSummary
from models.jobs import JobKind
from models.poses import pose_matrix
from models.world import MapSettings
from service.errors import NotFound, ValidationFailed
from service.images import decode_color, decode_depth
from service.queue.jobs import Job, JobDeferred, PermanentJobError
from service.queue.registry import JobContext
from service.store import Store
from service.store.locks import LockTimeout
from worker import priority
from worker.association import HistogramMatcher
from worker.cloud import bounding_box
from worker.decisions import AssociationRules, ClassRules
from worker.geometry import depth_to_metres
from worker.jobs import feature_map, frame_order
from worker.jobs.associate import (
    Associator,
    DescriptorCache,
    FrameAlignments,
    FrameClouds,
    encode_cloud,
)
from worker.jobs.documents import plane_doc, plane_from_doc, segment_doc, segment_id
from worker.jobs.frame_support import SUPPORT
from worker.pipeline import (
    PipelineConfig,
    SegmentDescriptor,
    describe_segment,
    find_segments,
    frame_geometry,
    icp_cloud,
    observe_planes,
    planes_as_seen,
    support_key,
    support_of,
    update_plane_state,
)

#: ICP clouds of recently seen frames, shared by the jobs of this worker process.
CLOUDS = FrameClouds(PipelineConfig().icp)
#: ... the colour crops of segments prepared for histogram matching (the same candidates are
#: met frame after frame; 256 MiB trades the CPU of preparing crops again against the
#: worker's peak memory, docs/benchmarks.md, "Figures moved out of the code") ...
_MATCHER = HistogramMatcher(max_bytes=256 << 20)
#: ... and the stored descriptors (voxels, crops, VFH) of candidate segments. All three are
#: keyed by frame or segment id, which the API never reuses for other content in a database.
_DESCRIPTORS = DescriptorCache(max_bytes=64 << 20)


def reset_caches() -> None:
    """Forget the cached clouds, crops and descriptors (a process that switches to another
    database, as the tests do, where frame ids repeat)."""
    from worker.jobs.backtrack import REGIONS  # that module imports this one

    REGIONS.clear()
    SUPPORT.clear()
    CLOUDS.clear()
    _MATCHER.clear()
    _DESCRIPTORS.clear()


MAP_LOCK_TTL_S = 120.0
#: How long association waits for a running clustering activation before the job retries.
ACTIVATION_WAIT_S = 900.0
ACTIVATION_POLL_S = 0.5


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


def pipeline_config(settings: MapSettings) -> tuple[PipelineConfig, AssociationRules]:
    """The pipeline's parameters and the association rules of a map's settings."""
    return (
        PipelineConfig(floor_z_m=settings.floor_z_m, floor_tolerance_m=settings.floor_tolerance_m),
        AssociationRules(
            classes=ClassRules(
                histogram=settings.histogram_threshold,
                dimension_ratio=settings.dimension_ratio_threshold,
                vfh=settings.vfh_threshold,
                flatness_split=settings.side_flatness_split,
                min_support=settings.class_min_support,
            )
        ),
    )


class Timer:
    def __init__(self) -> None:
        self.ms: dict[str, float] = {}

    @contextmanager
    def stage(self, name: str) -> Iterator[None]:
        start = time.perf_counter()
        try:
            yield
        finally:
            self.ms[name] = round(self.ms.get(name, 0.0) + 1000 * (time.perf_counter() - start), 2)


@contextmanager
def graph_lock(store: Store, lock: str, owner: str) -> Iterator[Store]:
    """Hold the map's lock with no clustering activation running, and give the store seen
    through the active graph slot. An activation sets its flag before it takes the map
    locks, so a worker that sees no flag under the lock may write the active slot."""
    deadline = time.monotonic() + ACTIVATION_WAIT_S
    while True:
        with store.locks.hold(lock, owner, ttl_s=MAP_LOCK_TTL_S):
            state = store.graph.active()
            if not state.activating:
                yield store.at_slot(state.slot)
                return
        if time.monotonic() > deadline:
            raise LockTimeout(f"a clustering activation ran for over {ACTIVATION_WAIT_S} s")
        time.sleep(ACTIVATION_POLL_S)


def _wait_turn(ctx: JobContext, frame: FrameDoc, stage: str) -> None:
    """``frame_order.wait_turn``; a frame deferred is queued again, as its job is."""
    try:
        frame_order.wait_turn(ctx, frame, stage)
    except JobDeferred:
        ctx.store.frames.set_state(frame.id, FrameState.QUEUED, only_from=FrameState.PROCESSING)
        raise


def run(ctx: JobContext, params: dict[str, Any]) -> dict[str, Any]:
    """Process one frame: decode, geometry, planes (merged into the map's, in frame order),
    segments and their descriptors, stored; the sparse feature map; association into the
    instance and class graph (in frame order); the frame's summary."""
    store = ctx.store
    frame = load_frame(store, str(params["frame_id"]))
    if frame.state == FrameState.PROCESSED and frame.summary is not None:
        return {"frame_id": frame.id, "skipped": "already processed"}
    if frame.state == FrameState.SKIPPED:  # decided at ingest; no job is queued for one
        return {"frame_id": frame.id, "skipped": "near a keyframe"}
    cpu_start = time.thread_time()
    store.frames.set_state(frame.id, FrameState.PROCESSING)
    timer = Timer()
    settings = store.maps.settings(frame.map_id)
    config, rules = pipeline_config(settings)
    owner = f"{ctx.job.id}:{ctx.job.attempts}"

    with timer.stage("decode"):
        try:
            color, _ = decode_color(load_blob(store, frame.color_blob))
            depth = decode_depth(load_blob(store, frame.depth_blob))
        except ValidationFailed as exc:  # damaged past what ingest checks: no retry mends it
            raise PermanentJobError(f"frame {frame.id}: {exc}") from exc
    with timer.stage("geometry"):
        intr = frame.intrinsics
        pose = pose_matrix(frame.pose.position.as_tuple(), frame.pose.orientation.as_tuple())
        geom = frame_geometry(
            color, depth, frame.depth_scale, (intr.fx, intr.fy, intr.cx, intr.cy), pose, config
        )
        depth_m = depth_to_metres(depth, frame.depth_scale)
        grid = depth_grid(depth_m)  # for "in sight?" later
    ctx.progress(0.2, "planes")
    observations, update = _merge_planes(ctx, frame, geom, config, owner, timer)
    if settings.disappearance:  # what the backtracking segmenter masks (frame_support)
        h, w = geom.full_size
        key = (frame.id, frame.depth_blob, support_key(config))
        SUPPORT.put(key, support_of(geom, observations), h * w)
    ctx.progress(0.4, "segments")
    descriptors, prepared, centres, docs = _store_segments(
        store, frame, geom, config, observations, update, timer
    )
    # the frame's ICP with earlier frames, made once for the feature map and association
    alignments = FrameAlignments(prepared, centres, config.icp, CLOUDS)
    found = None
    if settings.disappearance:  # Mason 2012 Sec. V, in the map's frame order
        with timer.stage("wait"):
            _wait_turn(ctx, frame, frame_order.FEATURES)
        cpu = time.thread_time()
        with timer.stage("features"):
            gray = cv2.cvtColor(color, cv2.COLOR_RGB2GRAY)
            found = feature_map.update(
                ctx, frame, gray, depth_m, pose, geom.valid_points, alignments, CLOUDS,
                settings, timer,
            )  # fmt: skip
        # the worker's core the stage took (the rest of its time it waited for the database)
        timer.ms["features_cpu"] = round(1000 * (time.thread_time() - cpu), 2)
    ctx.progress(0.6, "association")
    stats = _associate(
        ctx, frame, geom, config, rules, descriptors, alignments, owner, timer
    )
    if alignments.shared_s:  # of stage features_icp, what association took over
        timer.ms["icp_shared"] = round(1000 * alignments.shared_s, 2)
    for job_id, job_params in found.backtrack if found else []:
        ctx.jobs.enqueue(JobKind.BACKTRACK.value, job_params, job_id=job_id)
    summary = _finish(store, frame, geom, update, docs, stats, grid, timer, cpu_start)
    return {
        "frame_id": frame.id,
        "point_count": summary.point_count,
        "planes": update.observed,
        "segments": len(docs),
        "new_instances": stats.new_instances,
        "new_classes": stats.new_classes,
        "instance_edges": stats.instance_edges,
        "class_edges": stats.class_edges,
        "icp_runs": stats.icp_runs,
        "icp_cache_hits": stats.icp_cache_hits,
        "icp_shared": stats.icp_shared,
        "features": {**asdict(found), "backtrack": [j for j, _ in found.backtrack]}
        if found
        else None,
        "timings_ms": timer.ms,
    }


def _merge_planes(
    ctx: JobContext, frame: FrameDoc, geom: Any, config: PipelineConfig, owner: str,
    timer: Timer,
) -> tuple[list[Any], Any]:  # fmt: skip
    """The frame's horizontal planes, merged into the map's plane state in frame order
    (Mason 2014 Sec. IV): (this frame's observations, the update)."""
    store = ctx.store
    with timer.stage("planes"):
        observations = observe_planes(geom, config)
    with timer.stage("wait"):
        _wait_turn(ctx, frame, frame_order.PLANES)
    with timer.stage("planes"):
        with store.locks.hold(f"planes:{frame.map_id}", owner, ttl_s=MAP_LOCK_TTL_S):
            planes = [plane_from_doc(d) for d in store.planes.for_map(frame.map_id)]
            update = update_plane_state(
                planes, observations, lambda: store.counters.next("plane"), config
            )
            changed = [plane_doc(p) for p in update.planes if p.id in update.changed]
            store.planes.save(frame.map_id, changed, update.merged)
            store.frames.mark_planes_done(frame.id)
    return observations, update


def _store_segments(
    store: Store, frame: FrameDoc, geom: Any, config: PipelineConfig, observations: list[Any],
    update: Any, timer: Timer,
) -> tuple[list[SegmentDescriptor], Any, np.ndarray, list[dict[str, Any]]]:  # fmt: skip
    """The segments above the planes, their descriptors, and the frame's ICP cloud, stored:
    (descriptors, the prepared ICP cloud or None, segment centroids, segment documents)."""
    with timer.stage("segments"):
        seen = [(pid, o.hull) for pid, o in zip(update.observed, observations, strict=True)]
        planes_here = planes_as_seen(update, observations, config)
        masks = find_segments(geom, planes_here, config, seen)
    with timer.stage("descriptors"):
        descriptors = [
            describe_segment(geom, m, planes_here[m.plane], i, config) for i, m in enumerate(masks)
        ]
    with timer.stage("store"):
        centres = np.array([d.centroid for d in descriptors]).reshape(-1, 3)
        cloud = icp_cloud(geom, config, centres)
        prepared = CLOUDS.put(frame.id, cloud) if len(cloud) else None
        if len(cloud):
            blob = store.blobs.put(encode_cloud(cloud), content_type="application/x-cloud")
            store.frames.set_icp_cloud(frame.id, blob)
        docs = [segment_doc(frame, d) for d in descriptors]
        store.segments.upsert_many(docs)
    return descriptors, prepared, centres, docs


def _associate(
    ctx: JobContext, frame: FrameDoc, geom: Any, config: PipelineConfig,
    rules: AssociationRules, descriptors: list[SegmentDescriptor],
    alignments: FrameAlignments, owner: str, timer: Timer,
) -> Any:  # fmt: skip
    """Instance and class association of the frame's segments (Mason 2014 Sec. VI), in the
    map's frame order, under the map's graph lock; the associator's statistics."""
    with timer.stage("wait"):
        _wait_turn(ctx, frame, frame_order.GRAPH)
    with timer.stage("association"):
        lock = f"map:{frame.map_id}"
        with graph_lock(ctx.store, lock, owner) as graph, priority.urgent():  # others wait
            associator = Associator(
                graph,
                frame,
                alignments,
                rules=rules,
                descriptors=_DESCRIPTORS,
                matcher=_MATCHER,
                fx=geom.fx,
            )
            attached = {s.id for s in graph.segments.by_frame(frame.id) if s.instance_id}
            associator.associate_all(
                [
                    (segment_id(frame.id, d.index), d)
                    for d in descriptors
                    if segment_id(frame.id, d.index) not in attached
                ]  # else done by an earlier attempt
            )
    return associator.stats


def _finish(
    store: Store, frame: FrameDoc, geom: Any, update: Any, docs: list[dict[str, Any]],
    stats: Any, grid: Any, timer: Timer, cpu_start: float,
) -> FrameSummary:  # fmt: skip
    """The frame's summary, stored with the frame marked processed, and the latency
    statistics."""
    valid = geom.valid_points
    box = bounding_box(valid)
    summary = FrameSummary(
        point_count=int(len(valid)),
        bbox_min=Vec3(x=box[0][0], y=box[0][1], z=box[0][2]) if box else None,
        bbox_max=Vec3(x=box[1][0], y=box[1][1], z=box[1][2]) if box else None,
        plane_ids=update.observed,
        segment_ids=[d["_id"] for d in docs],
        icp_runs=stats.icp_runs,
        icp_cache_hits=stats.icp_cache_hits,
        icp_shared=stats.icp_shared,
        timings_ms=timer.ms,
        cpu_ms=round(1000 * (time.thread_time() - cpu_start), 2),
    )
    processed_at = utcnow()
    store.frames.mark_processed(frame.id, summary, processed_at=processed_at, depth_grid=grid)
    store.stats.record(
        {"frame_latency": max((processed_at - frame.received_at).total_seconds(), 0.0)},
        {"icp_runs": stats.icp_runs, "icp_cache_hits": stats.icp_cache_hits},
    )
    return summary


def on_dead(store: Store, job: Job) -> None:
    """A dead-lettered frame is marked failed with the job's last error."""
    frame_id = job.params.get("frame_id")
    if frame_id:
        store.frames.mark_failed(str(frame_id), job.error or "processing failed")
