"""``backtrack``: cut what disappeared out of the frames that had seen it (Mason 2012 Sec. VI)
and record it as a ``disappeared`` event; or, for clusters that entered the map where
earlier frames had seen the place empty (``appeared``, the paper's future work), cut the
new object out of the frames that see it now.

Seeds are the feature clusters gone around a frame (``worker.jobs.feature_map``). In each
stored frame that observed one, the seeds are moved into that frame's coordinates (ICP
against the frame that placed them, as in the feature-map stage) and handed to the
segmenter (``worker.backtrack``) with the frame's pipeline segments. Segments that share
clusters, in any frame, are one object: one event, merged with the stored events that
hold any of its clusters or cut the same segment out of one of its frames
(``_same_object``). A pipeline segment of its frame that covers most of a segment gives
the event its instance (the most pixels win)."""

from __future__ import annotations

import time
from collections import Counter
from dataclasses import dataclass
from typing import Any

import numpy as np

from models.clock import from_ts
from models.common import Vec3
from models.poses import pose_matrix
from models.world import FeatureEvent, FeatureSegment, MaskRle
from service.errors import NotFound
from service.images import decode_depth
from service.queue.registry import JobContext
from service.store.icp_cache import entry as icp_entry
from worker.backtrack import BacktrackSegment, FrameRegions, backtrack_segments, frame_regions
from worker.boxes import fifty_fifty
from worker.descriptors import mask_rle, pixel_box, rle_to_mask
from worker.geometry import depth_to_metres
from worker.graph import UnionFind
from worker.jobs.byte_lru import ByteLru
from worker.jobs.feature_map import CENTRE_STRIDE, into_frame
from worker.jobs.frame_support import SUPPORT
from worker.jobs.process_frame import CLOUDS
from worker.pipeline import PipelineConfig, support_key, support_pixels
from worker.registration import IcpResult, register

#: the most recent frames looked back at per job
MAX_FRAMES = 12
#: share of a backtracked segment's pixels a pipeline segment must cover to lend its instance
INSTANCE_OVERLAP = 0.5
EVENT_LOCK_TTL_S = 60.0


class RegionCache(ByteLru[tuple[str, str], FrameRegions]):
    """The frames' masked regions (``worker.backtrack.frame_regions``: RANSAC planes, depth
    edges, labels), least recently used dropped beyond ``max_bytes``. Consecutive
    backtrackings look back at the same recent frames, and their regions do not depend on
    the seeds. Keyed by frame and depth blob, which never change once written. About 2.5 MB
    a 640 x 480 frame. Shared by a worker's job slots."""

    def __init__(self, max_bytes: int = 64 << 20) -> None:
        super().__init__(max_bytes, size=lambda regions: regions.nbytes)


REGIONS = RegionCache()


def run(ctx: JobContext, params: dict[str, Any]) -> dict[str, Any]:
    store = ctx.store
    map_id, seeds = str(params["map_id"]), list(params["seeds"])
    if not seeds:
        return {"events": 0, "segments": 0, "frames": []}
    ids = np.array([int(s["id"]) for s in seeds], dtype=np.int64)
    points = np.array([s["point"] for s in seeds], dtype=np.float64).reshape(-1, 3)
    anchors = [str(s["anchor"]) for s in seeds]
    frames = look_back_frames(store, params)
    found: list[tuple[Any, BacktrackSegment, int | None]] = []
    views: list[tuple[Any, FrameView]] = []
    reused = 0  # frames whose regions this worker had made already
    for n, frame in enumerate(frames):
        ctx.progress(n / max(len(frames), 1), f"frame {frame.id}")
        view = frame_view(store, frame, points, anchors)
        if view is None:
            continue  # its images were dropped (never written, or by the retention policy)
        views.append((frame, view))
        reused += view.was_cached
        found.extend((frame, seg, instance) for seg, instance in view.cut(ids))
    elsewhere = _instance_elsewhere(views, found, ids)
    events = _events(map_id, params, found, elsewhere)
    found.extend(elsewhere)
    with store.locks.hold(f"feature-events:{map_id}", f"{ctx.job.id}", ttl_s=EVENT_LOCK_TTL_S):
        for event in events:
            old = _same_object(store, map_id, event)
            merged = _merge(event, old)
            store.feature_events.delete([e.id for e in old if e.id != merged.id])
            store.feature_events.save(merged)
    return {
        "events": len(events),
        "segments": len(found),
        "frames": [f.id for f in frames],
        "regions_reused": reused,
    }


def _pose(frame: Any) -> np.ndarray:
    return pose_matrix(frame.pose.position.as_tuple(), frame.pose.orientation.as_tuple())


@dataclass(frozen=True)
class FrameView:
    """A stored frame as the backtracking sees it: its regions, its camera, the seeds moved
    into its coordinates, and its own segments (instance, flat pixels)."""

    regions: FrameRegions
    camera: tuple[float, float, float, float]
    pose: np.ndarray
    here: np.ndarray  # the seeds' map points, aligned with this frame
    pipeline: list[tuple[int | None, np.ndarray]]
    was_cached: bool  # its regions were made already by this worker

    def cut(
        self, ids: np.ndarray, *, instances: set[int] | None = None
    ) -> list[tuple[BacktrackSegment, int | None]]:
        """Sec. VI on the frame: the segments the seeds (of the clusters ``ids``) cut out of
        it, each with the instance of the pipeline segment it covers. With ``instances``:
        only the frame's own segments of those instances that hold a seed
        (``_instance_elsewhere``)."""
        pipeline = [p for p in self.pipeline if instances is None or p[0] in instances]
        if instances is not None and not pipeline:
            return []
        parts = [p for _, p in pipeline]
        if instances is None:
            segments = backtrack_segments(self.regions, self.camera, self.pose, self.here, ids,
                                          pipeline_segments=parts)  # fmt: skip
        else:  # one seed is enough: the instance has its clusters elsewhere
            segments = backtrack_segments(self.regions, self.camera, self.pose, self.here, ids,
                                          pipeline_segments=parts, min_clusters=1,
                                          flood_fill=False)  # fmt: skip
        return [(seg, _instance_of(seg, pipeline)) for seg in segments]


def frame_view(store: Any, frame: Any, points: np.ndarray, anchors: list[str]) -> FrameView | None:
    """What Sec. VI needs of one stored frame for the seeds (map points ``points``, placed by
    the frames ``anchors``); None when the frame's depth image is gone."""
    if not frame.depth_blob or frame.images_dropped_at is not None:
        return None
    intr = frame.intrinsics
    camera = (intr.fx, intr.fy, intr.cx, intr.cy)
    pose = _pose(frame)
    regions = REGIONS.get((frame.id, frame.depth_blob))
    was_cached = regions is not None
    if regions is None:
        try:
            depth = decode_depth(store.blobs.get(frame.depth_blob))
        except NotFound:
            return None
        config = PipelineConfig()
        support = SUPPORT.get((frame.id, frame.depth_blob, support_key(config)))
        if support is None:  # not processed by this worker, or dropped since
            support = support_pixels(depth, frame.depth_scale, camera, pose, config)
        regions = frame_regions(
            depth_to_metres(depth, frame.depth_scale), camera, rng=0, support_pixels=support
        )
        REGIONS.put((frame.id, frame.depth_blob), regions)
    here = points.copy()
    others = sorted(set(anchors) - {frame.id})
    for anchor, result in _alignments(store, frame.id, others, points, anchors).items():
        sel = np.array([a == anchor for a in anchors])
        moved = into_frame(result, points[sel])
        if moved is not None:
            here[sel] = moved
    width, height = intr.width, intr.height
    pipeline = [
        (doc.instance_id, np.flatnonzero(rle_to_mask(doc.rle(), width, height).reshape(-1)))
        for doc in store.segments.by_frame(frame.id)
        if doc.has("mask")
    ]
    return FrameView(regions, camera, pose, here, pipeline, was_cached)


def _instance_elsewhere(
    views: list[tuple[Any, FrameView]], found: list[tuple[Any, BacktrackSegment, int | None]],
    ids: np.ndarray,
) -> list[tuple[Any, BacktrackSegment, int | None]]:  # fmt: skip
    """The object in the frames looked back at where nothing was cut for it: a segment the
    seeds cut lent it an instance (``_instance_of``), and in another of the frames, that
    instance's own segment (the same object at the same place, Mason 2014 Sec. VI) holding
    one seed whose depth agrees is the object there. Deviation from Sec. VI, whose three
    clusters a segment must hold: the object has them in the frame that lent the instance,
    and a frame seeing it from elsewhere sees few of them (the rest hidden or out of the
    image), so it was cut in fewer of the frames it was seen in."""
    instances = {inst for _, _, inst in found if inst}
    out: list[tuple[Any, BacktrackSegment, int | None]] = []
    for frame, view in views:
        missing = instances - {inst for f, _, inst in found if f.id == frame.id}
        if missing:
            out.extend((frame, seg, inst) for seg, inst in view.cut(ids, instances=missing))
    return out


def look_back_frames(store: Any, params: dict[str, Any]) -> list[Any]:
    """The stored frames to cut the seeds out of, newest first, at most MAX_FRAMES: those
    that observed the seeds' clusters (Sec. VI: "the frames that contained the missing
    clusters"; a cluster remembers its latest few); for ``disappeared``, less the frame
    that missed them."""
    frame_ids = {f for s in params["seeds"] for f in s["frames"]}
    if str(params.get("kind", "disappeared")) == "disappeared":
        frame_ids -= {str(params["frame_id"])}
    frames = list(store.frames.get_many(sorted(frame_ids)).values())
    return sorted(frames, key=lambda f: (f.stamp, f.id), reverse=True)[:MAX_FRAMES]


def _alignments(
    store: Any, frame_id: str, others: list[str], points: np.ndarray, anchors: list[str]
) -> dict[str, IcpResult]:
    """ICP of the frame looked back at onto each frame that placed seeds in it: from the
    ICP cache where the pair was aligned already (by association, or an earlier
    backtracking: the same frames are looked back at again and again), else made around
    the seeds it placed and cached. Pairs with a frame without an ICP cloud are left out."""
    key = CLOUDS.params.key()
    cached = store.icp_cache.get_many(frame_id, others, key)
    out: dict[str, IcpResult] = {}
    made = []
    # this frame's ICP cloud, read only when a pair is not cached
    mine = CLOUDS.get(store, frame_id) if set(others) - set(cached) else None
    for anchor in others:
        doc = cached.get(anchor)
        if doc is not None:
            out[anchor] = IcpResult(doc.correction_for(frame_id), doc.fitness, doc.rmse,
                                    doc.accepted)  # fmt: skip
            continue
        target = CLOUDS.get(store, anchor)
        if mine is None or target is None:
            continue
        start = time.perf_counter()
        sel = np.array([a == anchor for a in anchors])
        result = register(mine, target, CLOUDS.params, centres=points[sel][::CENTRE_STRIDE])
        out[anchor] = result
        made.append(
            icp_entry(frame_id, anchor, key, transform=result.transform.reshape(-1).tolist(),
                      fitness=result.fitness, rmse=result.rmse, accepted=result.accepted,
                      seconds=time.perf_counter() - start)  # fmt: skip
        )
    store.icp_cache.put_many(made)
    return out


def _instance_of(
    seg: BacktrackSegment, pipeline: list[tuple[int | None, np.ndarray]]
) -> int | None:
    """The instance of the frame's pipeline segment (instance, pixels) that covers most of
    the segment, if it covers at least INSTANCE_OVERLAP of it."""
    best, best_overlap = None, 0
    for instance, pixels in pipeline:
        if not instance:
            continue
        overlap = int(np.intersect1d(pixels, seg.pixels, assume_unique=True).size)
        if overlap > best_overlap:
            best, best_overlap = instance, overlap
    return best if best_overlap >= INSTANCE_OVERLAP * len(seg.pixels) else None


def _events(
    map_id: str, params: dict[str, Any], cut: list[tuple[Any, BacktrackSegment, int | None]],
    elsewhere: list[tuple[Any, BacktrackSegment, int | None]] | None = None,
) -> list[FeatureEvent]:
    """Segments sharing a cluster are one object: one event each; a segment found by its
    instance (``_instance_elsewhere``) is the event of the first cut that lent it."""
    found = cut + (elsewhere or [])
    uf: UnionFind[tuple[int, int]] = UnionFind()  # (0, segment) and (1, cluster) nodes
    first_of: dict[int, int] = {}  # instance: its first cut segment
    for k, (_, seg, instance) in enumerate(found):
        uf.add((0, k))
        for c in seg.cluster_ids.tolist():
            uf.add((1, int(c)))
            uf.union((0, k), (1, int(c)))
        if instance and k < len(cut):
            first_of.setdefault(instance, k)
        elif instance in first_of:
            uf.union((0, k), (0, first_of[instance]))
    groups: dict[tuple[int, int], list[int]] = {}
    for k in range(len(found)):
        groups.setdefault(uf.find((0, k)), []).append(k)
    events = []
    for members in groups.values():
        segs = []
        clusters: set[int] = set()
        for k in members:
            frame, seg, instance = found[k]
            u0, v0, u1, v1 = pixel_box(seg.pixels, frame.intrinsics.width)
            rle = mask_rle(seg.pixels, frame.intrinsics.width)
            segs.append(FeatureSegment(
                frame_id=frame.id, stamp=frame.stamp, box=(u0, v0, u1, v1),
                mask=MaskRle.model_validate(rle),
                pixels=int(seg.pixels.size), centroid=Vec3(x=seg.centroid[0], y=seg.centroid[1],
                z=seg.centroid[2]), clusters=int(seg.cluster_ids.size), instance_id=instance,
            ))  # fmt: skip
            clusters.update(int(c) for c in seg.cluster_ids)
        events.append(_event(map_id, params, segs, sorted(clusters)))
    return events


def _event(
    map_id: str, params: dict[str, Any], segs: list[FeatureSegment], clusters: list[int]
) -> FeatureEvent:
    segs = sorted(_one_per_instance(segs), key=lambda s: (s.stamp, s.frame_id))
    votes = Counter(s.instance_id for s in segs if s.instance_id is not None)
    centre = np.mean([[s.centroid.x, s.centroid.y, s.centroid.z] for s in segs], axis=0)
    kind = str(params.get("kind", "disappeared"))
    return FeatureEvent.model_validate({
        "_id": f"{map_id}:{'a' if kind == 'appeared' else ''}{clusters[0]}",
        "map_id": map_id,
        "kind": kind,
        "noticed_at": from_ts(float(params["stamp"])),
        "noticed_frame": str(params["frame_id"]),
        "last_seen": segs[-1].stamp,
        "position": Vec3(x=float(centre[0]), y=float(centre[1]), z=float(centre[2])),
        "clusters": clusters,
        "segments": segs,
        "instance_id": votes.most_common(1)[0][0] if votes else None,
    })  # fmt: skip


def _one_per_instance(segs: list[FeatureSegment]) -> list[FeatureSegment]:
    """An event's segments of one instance in one frame joined into one: the pipeline's
    pieces of an object (parted at a crease or a colour edge, each holding seeds) are one
    object there, as they are one sighting (``worker.jobs.associate``). The centroid is
    the pieces' weighted by their pixels (their points are not kept)."""
    groups: dict[tuple[str, int], list[FeatureSegment]] = {}
    out = []
    for seg in segs:
        if seg.instance_id is None:
            out.append(seg)
        else:
            groups.setdefault((seg.frame_id, seg.instance_id), []).append(seg)
    for pieces in groups.values():
        if len(pieces) == 1:
            out.extend(pieces)
            continue
        u0 = min(p.box[0] for p in pieces)
        v0 = min(p.box[1] for p in pieces)
        u1 = max(p.box[2] for p in pieces)
        v1 = max(p.box[3] for p in pieces)
        canvas = np.zeros((v1, u1), bool)  # the image up to the pieces' far corner
        for p in pieces:
            canvas |= rle_to_mask(p.mask.model_dump(), u1, v1)
        pixels = np.flatnonzero(canvas)
        weights = np.array([p.pixels for p in pieces], dtype=np.float64)
        centre = np.array([[p.centroid.x, p.centroid.y, p.centroid.z] for p in pieces])
        c = weights @ centre / weights.sum()
        out.append(pieces[0].model_copy(update={
            "box": (u0, v0, u1, v1), "mask": MaskRle.model_validate(mask_rle(pixels, u1)),
            "pixels": int(pixels.size), "centroid": Vec3(x=float(c[0]), y=float(c[1]),
            z=float(c[2])), "clusters": sum(p.clusters for p in pieces),
        }))  # fmt: skip
    return out


def _same_object(store: Any, map_id: str, event: FeatureEvent) -> list[FeatureEvent]:
    """The stored events of the event's kind that are its object: those holding any of its
    clusters, and those that cut the same segment out of one of its frames (boxes that
    each cover half of the other: another backtracking, seeded with other clusters of the
    same object, took the same pipeline segment)."""
    found = {e.id: e for e in store.feature_events.holding(map_id, event.clusters,
                                                           kind=event.kind)}  # fmt: skip
    mine: dict[str, list[tuple[int, int, int, int]]] = {}
    for s in event.segments:
        mine.setdefault(s.frame_id, []).append(s.box)
    for other in store.feature_events.seen_in(map_id, sorted(mine), kind=event.kind):
        if other.id not in found and any(
            fifty_fifty(s.box, box) for s in other.segments for box in mine.get(s.frame_id, [])
        ):
            found[other.id] = other
    return list(found.values())


def _merge(new: FeatureEvent, old: list[FeatureEvent]) -> FeatureEvent:
    """One event from a new one and the stored events of its object (``_same_object``):
    the earliest notice keeps its id and time; clusters are joined, and segments, one of
    those that cut the same thing out of a frame (the one seeded by most clusters)."""
    if not old:
        return new
    first = min(old, key=lambda e: (e.noticed_at, e.id))
    kept: dict[str, list[FeatureSegment]] = {}
    every = [s for e in [*old, new] for s in e.segments]
    for seg in sorted(every, key=lambda s: (-s.clusters, -s.pixels)):
        here = kept.setdefault(seg.frame_id, [])
        if not any(fifty_fifty(seg.box, k.box) for k in here):
            here.append(seg)
    clusters = sorted({c for e in [*old, new] for c in e.clusters})
    merged = _event(new.map_id, {"stamp": first.noticed_at.timestamp(),
                                 "frame_id": first.noticed_frame, "kind": new.kind},
                    [s for segs in kept.values() for s in segs], clusters)  # fmt: skip
    return merged.model_copy(update={"event_id": first.id})
