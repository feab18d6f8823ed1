"""Association of a frame's new segments with earlier ones (Mason 2014 Sec. VI): candidates
from the spatial grid, hull pre-filter, whole-frame ICP (cached in ``icp_cache``), voxel
overlap -> instance edges; dimension-indexed candidates, histogram/dimension/VFH tests ->
class edges; then the graph update. Runs under the map's lock."""

from __future__ import annotations

import threading
import time
import zlib
from collections import OrderedDict
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from models.association import IcpAlignmentDoc
from models.frames import FrameDoc
from models.segments import SegmentDoc
from service.store import Store
from service.store.edges import CLASS, INSTANCE
from service.store.icp_cache import entry as icp_entry
from service.store.segments import SELECTION_FIELDS
from service.store.shapes import ShapeEntry
from worker import decisions
from worker.association import (
    DEFAULT_TOLERANCE_VOXELS,
    PART_MIN_UNMEASURED,
    FootprintView,
    HistogramMatcher,
    class_scores,
    exposure_gain,
    fused_keys,
    part_of,
    voxel_overlap,
    with_gain,
)
from worker.descriptors import decode_keys, transform_keys, voxel_centres
from worker.jobs.documents import Candidate, candidate, descriptor_candidate, sighting, vec
from worker.jobs.graph_updates import GraphWrites, IdPool, attach_segment
from worker.pipeline import SegmentDescriptor
from worker.polygons import expand_hull, hulls_overlap
from worker.registration import IcpParams, IcpResult, PreparedCloud, register

#: The most recent segments of each nearby instance that are tested for overlap.
CANDIDATES_PER_INSTANCE = 3
#: Localization error the 2-D hull pre-filter allows for (ICP corrects it afterwards): two
#: frames with 3 cm / 1.5 deg errors each disagree by up to ~10 cm at 2 m (tiny world:
#: intra-instance recall 0.75 with 10 cm against 0.63 with 5 cm).
HULL_SLACK_M = 0.10
#: Frames aligned with ICP per new frame (the rest use the localization poses); tiny world:
#: intra-instance recall 0.94 with 4-6 frames against 0.75 with 2, at +0.05 s a frame.
#: Office world (two-stage ICP, 28 ms a pair): 6 frames against 4 gave intra-instance recall
#: 0.931 against 0.926, and pose-only comparisons made 5 of the 8 wrong instance edges.
MAX_ICP_FRAMES = 6
#: Class association looks at this many dimension-compatible segments, newest first,
CLASS_CANDIDATES = 80
#: ... and at most this many per other instance.
CLASS_CANDIDATES_PER_INSTANCE = 2
#: Besides its candidates, a sighting's position (``fused_position``) takes in up to this
#: many more views of each instance it joins, from the same place, spread over time
#: (moved with the ICP corrections already computed; none is run for them).
FUSION_VIEWS_PER_INSTANCE = 12


_IDENTITY = np.eye(4)


def _evenly_spaced(docs: list[SegmentDoc], n: int) -> list[SegmentDoc]:
    """At most ``n`` of the documents, evenly spaced through the list."""
    if len(docs) <= n:
        return docs
    if n <= 1:
        return docs[:n]
    return [docs[round(k * (len(docs) - 1) / (n - 1))] for k in range(n)]


#: An ICP cloud blob: this tag, then float32 x, y, z per point. zlib (level 1), used before,
#: made it 11% smaller (80 against 90 KiB a frame on the office world) for 2.5 ms a frame.
CLOUD_TAG = b"OWC1"


def encode_cloud(points: np.ndarray) -> bytes:
    return CLOUD_TAG + np.asarray(points, dtype="<f4").tobytes()


def decode_cloud(blob: bytes) -> np.ndarray:
    """Points of a blob from ``encode_cloud``, or of an older zlib-compressed one."""
    raw = blob[len(CLOUD_TAG) :] if blob.startswith(CLOUD_TAG) else zlib.decompress(blob)
    return np.frombuffer(raw, dtype="<f4").reshape(-1, 3)


class FrameClouds:
    """ICP clouds of recent frames, prepared (downsampled, normals) once and kept in memory:
    a worker aligns new frames with the same neighbouring frames again and again. A frame
    holds about 4,000 points over its two stages (~0.2 MB); with 48 frames, reloading
    evicted ones was 4% of an office worker's time (a session there is 38 frames, and a
    new frame is aligned with frames of earlier sessions). Shared by a worker's job slots."""

    def __init__(self, params: IcpParams, capacity: int = 128) -> None:
        self.params = params
        self.capacity = capacity
        self._items: OrderedDict[str, PreparedCloud] = OrderedDict()
        self._lock = threading.Lock()

    def put(self, frame_id: str, cloud: np.ndarray) -> PreparedCloud:
        prepared = PreparedCloud(cloud, self.params)
        with self._lock:
            self._items[frame_id] = prepared
            self._items.move_to_end(frame_id)
            while len(self._items) > self.capacity:
                self._items.popitem(last=False)
        return prepared

    def clear(self) -> None:
        with self._lock:
            self._items.clear()

    def get(self, store: Store, frame_id: str) -> PreparedCloud | None:
        with self._lock:
            held = self._items.get(frame_id)
            if held is not None:
                self._items.move_to_end(frame_id)
                return held
        frame = store.frames.get(frame_id)
        blob = frame.icp_cloud_blob if frame else None
        if not blob:
            return None
        return self.put(frame_id, decode_cloud(store.blobs.get(blob)))


@dataclass(frozen=True)
class _Placed:
    """A segment of the frame as attached: the voxels its sighting's position is the centre
    of, and the earlier views of its instance its voxels overlapped."""

    seg_id: str
    keys: np.ndarray
    views: list[Candidate]
    instance_id: int
    class_id: int


class FrameAlignments:
    """ICP of one new frame with earlier frames (Mason 2014 Sec. VI-A), made the way
    association makes them (the frame's ICP cloud onto the other's, around the frame's
    segments) and kept for the frame: the feature-map stage, which runs first, aligns
    with the frames that placed its clusters, and association takes those results instead
    of running the same ICP again (each result is used, cached and counted by association
    as its own: its decisions do not depend on which stage ran the ICP)."""

    def __init__(
        self, cloud: PreparedCloud | None, centres: np.ndarray, params: IcpParams,
        clouds: FrameClouds,
    ) -> None:  # fmt: skip
        self.cloud = cloud
        self.centres = centres
        self.params = params
        self.clouds = clouds
        self._done: dict[str, tuple[IcpResult, float]] = {}
        #: seconds of the ICP made before association asked and taken by it
        self.shared_s = 0.0

    def made(self, other_frame: str) -> bool:
        """Whether the ICP with ``other_frame`` was made already."""
        return other_frame in self._done

    def align(self, store: Store, other_frame: str) -> tuple[IcpResult, float] | None:
        """(result, seconds) of this frame onto ``other_frame``; None when either has no
        ICP cloud (nothing to register: the poses are kept)."""
        if other_frame in self._done:
            return self._done[other_frame]
        target = self.clouds.get(store, other_frame)
        if target is None or self.cloud is None:
            return None
        start = time.perf_counter()
        result = register(self.cloud, target, self.params, centres=self.centres)
        self._done[other_frame] = (result, time.perf_counter() - start)
        return self._done[other_frame]


class DescriptorCache:
    """Descriptor fields (stored bytes) of earlier segments, least recently used dropped
    beyond ``max_bytes``. They never change once written, and a worker reads the same
    candidates frame after frame: on the office world each was read about ten times, at
    about 0.35 ms a document on the embedded database. Shared by a worker's job slots."""

    def __init__(self, max_bytes: int = 64 << 20) -> None:
        self.max_bytes = max_bytes
        self._items: OrderedDict[str, dict[str, bytes]] = OrderedDict()
        self._bytes = 0
        self._lock = threading.Lock()

    def clear(self) -> None:
        with self._lock:
            self._items.clear()
            self._bytes = 0

    def fetch(self, store: Store, ids: list[str], fields: tuple[str, ...]) -> dict[str, Any]:
        """{segment id: {field: bytes}} for ``ids``, reading only what is not held."""
        out: dict[str, dict[str, bytes]] = {}
        missing = []
        with self._lock:
            for i in ids:
                held = self._items.get(i)
                if held is not None and all(f in held for f in fields):
                    self._items.move_to_end(i)
                    out[i] = held
                else:
                    missing.append(i)
        read = store.segments.descriptors(missing, fields).items()  # outside the lock
        with self._lock:
            for i, doc in read:
                entry = dict(self._items.pop(i, {}))
                self._bytes -= sum(len(v) for v in entry.values())
                entry.update({f: bytes(getattr(doc, f)) for f in fields if doc.has(f)})
                self._items[i] = out[i] = entry
                self._bytes += sum(len(v) for v in entry.values())
            while self._bytes > self.max_bytes and self._items:
                _, dropped = self._items.popitem(last=False)
                self._bytes -= sum(len(v) for v in dropped.values())
        return out


@dataclass
class AssociationStats:
    candidates: int = 0
    icp_runs: int = 0
    icp_cache_hits: int = 0
    icp_shared: int = 0  # of icp_runs, made by the feature-map stage (FrameAlignments)
    instance_edges: int = 0
    class_pairs: int = 0
    class_edges: int = 0
    new_instances: int = 0
    new_classes: int = 0
    merged_instances: list[int] = field(default_factory=list)
    merged_classes: list[int] = field(default_factory=list)
    icp_seconds: float = 0.0


class Associator:
    """Associates the segments of one frame; holds the per-frame ICP transforms."""

    def __init__(
        self,
        store: Store,
        frame: FrameDoc,
        alignments: FrameAlignments,
        *,
        rules: decisions.AssociationRules,
        descriptors: DescriptorCache | None = None,
        matcher: HistogramMatcher | None = None,
        tolerance: int = DEFAULT_TOLERANCE_VOXELS,
        fx: float | None = None,
    ) -> None:
        self.store = store
        self.frame = frame
        # the frame's ICP cloud, segment centroids (ICP looks around them) and parameters,
        # and its alignments made so far (the feature map's among them)
        self.alignments = alignments
        self.icp = alignments.params
        self.rules = rules
        self.fx = fx  # focal length (px) the segments' points were measured at
        self.descriptors = descriptors or DescriptorCache(max_bytes=0)
        self.stats = AssociationStats()
        self.matcher = matcher or HistogramMatcher()
        self.tolerance = tolerance
        self._transforms: dict[str, np.ndarray] = {}
        self._icp_cached: dict[str, IcpAlignmentDoc] = {}  # read ahead by plan_icp ...
        self._icp_looked: set[str] = set()  # ... for these frames
        self._icp_new: list[dict[str, Any]] = []  # results to cache, written by plan_icp
        self._aligned = 0
        self._registered: set[str] = set()  # frames with an accepted ICP correction
        self._edges: list[dict[str, Any]] = []
        self._cells: dict[str, list[int]] = {}
        self._shapes: dict[str, ShapeEntry] = {}
        self._attached: list[Candidate] = []  # this frame's segments, once attached
        self._placed: list[_Placed] = []  # ... all of them, with their sightings' union
        #: instances others were merged into: the segments those held
        self._absorbed: dict[int, list[str]] = {}
        self._fusion: dict[str, list[SegmentDoc]] = {}  # further views, for positions
        #: the candidates' documents (SELECTION_FIELDS) read for the frame
        self._selection_docs: dict[str, SegmentDoc] = {}
        self._graph = GraphWrites(store)  # the frame's graph writes, sent by flush
        self._noise_scale = 1.0  # decisions.noise_scale of the instances around (associate_all)
        self._heights: dict[tuple[Any, float], decisions.Height | None] = {}  # _consensus

    # -- ICP -------------------------------------------------------------------------------
    def correction(self, other_frame: str) -> np.ndarray:
        """4x4 moving this frame's map-frame points onto ``other_frame``'s (Mason VI-A)."""
        if other_frame in self._transforms:
            return self._transforms[other_frame]
        key = self.icp.key()
        if other_frame in self._icp_looked:  # plan_icp read the cache for it
            cached = self._icp_cached.get(other_frame)
        else:
            cached = self.store.icp_cache.get(self.frame.id, other_frame, key)
        if cached is not None:
            self.stats.icp_cache_hits += 1
            transform = cached.correction_for(self.frame.id)
            if cached.accepted:
                self._registered.add(other_frame)
        else:
            shared = self.alignments.made(other_frame)
            aligned = self.alignments.align(self.store, other_frame)
            if aligned is None:  # nothing to register: keep the poses
                return np.eye(4)
            result, seconds = aligned
            self.stats.icp_shared += shared
            self.alignments.shared_s += seconds if shared else 0.0
            self.stats.icp_seconds += seconds
            self.stats.icp_runs += 1
            self._icp_new.append(
                icp_entry(
                    self.frame.id,
                    other_frame,
                    key,
                    transform=result.transform.reshape(-1).tolist(),
                    fitness=result.fitness,
                    rmse=result.rmse,
                    accepted=result.accepted,
                    seconds=seconds,
                )
            )
            transform = result.transform
            if result.accepted:
                self._registered.add(other_frame)
        self._transforms[other_frame] = transform
        return transform

    # -- candidates (batched over the frame) ----------------------------------------------
    def _candidates(
        self, light: list[SegmentDoc], fields: tuple[str, ...]
    ) -> dict[str, Candidate]:
        """Candidates for the chosen light documents (read with SELECTION_FIELDS), with the
        descriptor ``fields`` joined in from one more query."""
        docs = {d.id: d for d in light}
        heavy = self.descriptors.fetch(self.store, sorted(docs), fields)
        return {i: candidate(d, self.store, heavy.get(i, {})) for i, d in docs.items()}

    def _instance_candidates(
        self, items: list[tuple[str, SegmentDescriptor]]
    ) -> dict[str, list[Candidate]]:
        """Per new segment, earlier segments in the same place (Mason VI-A): from the grid
        cells, kept if their 2-D hulls overlap (with slack for localization), the most
        recent few of each nearby instance."""
        cells = sorted({c for _, d in items for c in d.cells})
        by_cell = self.store.cells.segments_by_cell(self.frame.map_id, cells)
        mine = self.frame.id + ":"
        all_ids = {i for ids in by_cell.values() for i in ids if not i.startswith(mine)}
        light = {d.id: d for d in self.store.segments.many(sorted(all_ids), SELECTION_FIELDS)}
        self._selection_docs = light
        chosen: dict[str, list[SegmentDoc]] = {}
        for seg_id, d in items:
            ids = {i for c in d.cells for i in by_cell.get(c, ()) if i in light}
            grown = expand_hull(d.hull, HULL_SLACK_M)
            near = [
                light[i]
                for i in ids
                if light[i].instance_id and hulls_overlap(grown, light[i].hull)
            ]
            per: dict[int, int] = {}
            picked: list[SegmentDoc] = []
            rest: dict[int, list[SegmentDoc]] = {}
            for c in sorted(near, key=lambda c: -c.stamp):
                iid = c.instance_id
                if per.get(iid, 0) < CANDIDATES_PER_INSTANCE:
                    per[iid] = per.get(iid, 0) + 1
                    picked.append(c)
                else:
                    rest.setdefault(iid, []).append(c)
            chosen[seg_id] = picked
            self._fusion[seg_id] = [
                c for cs in rest.values() for c in _evenly_spaced(cs, FUSION_VIEWS_PER_INSTANCE)
            ]
        # the crop too: it is needed for every pair that passes the voxel test, and the
        # embedded database's cost is per document, not per field
        loaded = self._candidates([c for cs in chosen.values() for c in cs], ("voxels", "crop"))
        return {sid: [loaded[c.id] for c in cs if c.id in loaded] for sid, cs in chosen.items()}

    def _fusion_views(
        self, seg_id: str, instances: set[int]
    ) -> list[tuple[np.ndarray, np.ndarray]]:
        """(voxels, correction) of the further views of ``instances`` kept for the new
        segment's position; frames not aligned for this one are taken as they are."""
        light = [c for c in self._fusion.get(seg_id, []) if c.instance_id in instances]
        if not light:
            return []
        loaded = self._candidates(light, ("voxels",))
        return [(c.voxels, self._transforms.get(c.frame_id, _IDENTITY)) for c in loaded.values()]

    def _comparable(
        self,
        dims: tuple[float, float, float],
        view_depth_m: float,
        d: SegmentDescriptor,
        flatness: float | None = None,
    ) -> bool:
        """Whether a segment of these dimensions, seen at this depth, is scored as a class
        pair with ``d`` (``worker.decisions.comparable``; flatness None: not known yet, as
        in the dimension index)."""
        return decisions.comparable(
            dims, view_depth_m, flatness, d.dims_tuple, d.view_depth_m, d.flatness,
            self.rules.classes, fx=self.fx,
        )  # fmt: skip

    def _class_candidates(
        self, items: list[tuple[str, SegmentDescriptor]]
    ) -> dict[str, list[Candidate]]:
        """Per new segment, earlier segments whose height, width and depth are each within
        the ratio V (from the dimension index), newest first, a few per instance; pairs
        viewed at depths more than 1 m apart are skipped (Mason VI-B: too different in
        scale to compare), and so are pairs of different heights or side shapes
        (``worker.decisions.comparable``)."""
        ratio = self.rules.classes.dimension_ratio
        found = self.store.shapes.lookup(self.frame.map_id, [d.dims_tuple for _, d in items], ratio)
        ids = {
            sid: {
                e.segment_id
                for e in entries
                if e.dims is None
                or e.view_depth_m is None
                or self._comparable(e.dims, e.view_depth_m, d)
            }
            for (sid, d), entries in zip(items, found, strict=True)
        }
        mine = self.frame.id + ":"
        all_ids = {i for found in ids.values() for i in found if not i.startswith(mine)}
        # those the instance candidates read are read again only if not yet (no segment is
        # attached between the two, so they are as they would be read now)
        light = dict(self._selection_docs)
        unread = sorted(all_ids - light.keys())
        light.update((d.id, d) for d in self.store.segments.many(unread, SELECTION_FIELDS))
        chosen: dict[str, list[SegmentDoc]] = {}
        for seg_id, d in items:
            per: dict[int, int] = {}
            picked: list[SegmentDoc] = []
            docs = sorted((light[i] for i in ids[seg_id] if i in light), key=lambda c: -c.stamp)
            for c in docs:
                iid = c.instance_id
                dims = (c.dims["height"], c.dims["width"], c.dims["depth"])
                if not iid or not self._comparable(dims, float(c.view_depth_m), d, c.flatness):
                    continue
                if (
                    per.get(iid, 0) >= CLASS_CANDIDATES_PER_INSTANCE
                    or len(picked) >= CLASS_CANDIDATES
                ):
                    continue
                per[iid] = per.get(iid, 0) + 1
                picked.append(c)
            chosen[seg_id] = picked
        loaded = self._candidates([c for cs in chosen.values() for c in cs], ("crop", "vfh"))
        return {sid: [loaded[c.id] for c in cs if c.id in loaded] for sid, cs in chosen.items()}

    def plan_icp(self, candidates: list[Candidate]) -> None:
        """Align with at most MAX_ICP_FRAMES earlier frames per new frame: those holding
        the most candidates (then the newest). Candidates in other frames are compared
        with the localization poses alone (the voxel tolerance absorbs part of the error)."""
        counts: dict[str, tuple[int, float]] = {}
        for c in candidates:
            n, stamp = counts.get(c.frame_id, (0, 0.0))
            counts[c.frame_id] = (n + 1, max(stamp, c.stamp))
        ranked = sorted(counts, key=lambda f: (-counts[f][0], -counts[f][1]))
        wanted = [f for f in ranked if f not in self._transforms]
        wanted = wanted[: max(MAX_ICP_FRAMES - self._aligned, 0)]
        # the cache is read for all the pairs in one query and written in one bulk
        self._icp_cached = self.store.icp_cache.get_many(self.frame.id, wanted, self.icp.key())
        self._icp_looked = set(wanted)
        for frame_id in ranked:
            if frame_id in self._transforms:
                continue
            if self._aligned >= MAX_ICP_FRAMES:
                self._transforms.setdefault(frame_id, np.eye(4))
            else:
                self.correction(frame_id)
                self._aligned += 1
        self._icp_cached, self._icp_looked = {}, set()
        self.flush_icp()

    def flush_icp(self) -> None:
        """Cache the ICP results made since the last flush (one bulk write)."""
        self.store.icp_cache.put_many(self._icp_new)
        self._icp_new = []

    # -- the frame -------------------------------------------------------------------------
    def associate_all(self, items: list[tuple[str, SegmentDescriptor]]) -> None:
        """Associate the frame's new segments in order; the reads for all of them are
        batched, the graph updates are made one segment at a time."""
        if not items:
            return
        self._instance_ids = IdPool(self.store, "instance", len(items))
        self._class_ids = IdPool(self.store, "class", len(items))
        instance_candidates = self._instance_candidates(items)
        everything = [c for cs in instance_candidates.values() for c in cs]
        self.stats.candidates += len(everything)
        self.plan_icp(everything)
        overlaps: dict[str, list[tuple[Candidate, bool, int, int, int]]] = {}
        for seg_id, d in items:
            rows = []
            moved_to: dict[str, np.ndarray] = {}  # the voxels moved into each other frame
            for c in instance_candidates[seg_id]:
                if c.frame_id not in moved_to:
                    moved_to[c.frame_id] = transform_keys(d.voxels, self.correction(c.frame_id))
                moved = moved_to[c.frame_id]
                same, a_in_b, b_in_a = voxel_overlap(moved, c.voxels, tolerance=self.tolerance)
                rows.append((c, same, a_in_b, b_in_a, len(moved)))
            overlaps[seg_id] = rows
        class_candidates = self._class_candidates(items)
        # the graph documents the segments may join, in two queries rather than two a segment
        known = everything + [c for cs in class_candidates.values() for c in cs]
        instances = self._graph.preload("instances", {int(c.instance_id or 0) for c in known})
        # the sensor's height noise, as the views of the objects around show it
        self._noise_scale = decisions.noise_scale(
            [(h, depth) for h, depth in d.height_views or []] for d in instances
        )
        classes = {int(c.class_id or 0) for c in known}
        self._graph.preload("classes", classes | {d.class_id or 0 for d in instances})
        for seg_id, d in items:
            self._associate(seg_id, d, overlaps[seg_id], class_candidates[seg_id])
        self._refine_positions()
        self.flush()

    def _refine_positions(self) -> None:
        """Sightings placed from more of their object (``fused_position``'s union):
        the pieces of one object in this frame (an occluder or a transparent part cuts it)
        make one sighting, at the union of their views; and an earlier view whose voxels
        this one's overlapped, with a position from fewer voxels than this frame's union,
        takes that one, moved into its frame (else the first, partial view of an object
        keeps the centre of the corner it saw; docs/benchmarks.md, eighteenth stop)."""
        groups: dict[int, list[_Placed]] = {}
        for p in self._placed:
            found = self._graph.resolve("instances", p.instance_id)
            groups.setdefault(found[0] if found else p.instance_id, []).append(p)
        for iid, pieces in groups.items():
            found = self._graph.resolve("instances", iid)
            cid = int(found[1].class_id or 0) if found else pieces[0].class_id
            keys = np.unique(np.concatenate([p.keys for p in pieces]))
            centre = voxel_centres(keys).mean(axis=0)
            if len(pieces) > 1:
                for p in pieces:
                    self._graph.set_position(p.seg_id, vec(centre), len(keys), iid, cid)
            for c in {c.id: c for p in pieces for c in p.views}.values():
                if c.frame_id == self.frame.id or c.position_voxels is None:
                    continue  # older documents keep theirs
                if c.position_voxels < len(keys):
                    t = self.correction(c.frame_id)
                    there = centre @ t[:3, :3].T + t[:3, 3]
                    self._graph.set_position(c.id, vec(there), len(keys), iid, cid)
        absorbed: dict[int, tuple[int, list[str]]] = {}  # by the surviving id now
        for into, seg_ids in self._absorbed.items():
            found = self._graph.resolve("instances", into)
            if found is not None:
                cid, held = absorbed.setdefault(found[0], (int(found[1].class_id or 0), []))
                held.extend(seg_ids)
        for iid, (cid, seg_ids) in sorted(absorbed.items()):
            self._place_merged(iid, cid, seg_ids)

    def _place_merged(self, iid: int, cid: int, absorbed: list[str]) -> None:
        """After instances were merged into ``iid`` (the segments they held:
        ``absorbed``): an earlier frame that held views of more than one of them has them as
        one sighting too (the rule ``_refine_positions`` applies to a frame's own pieces), at
        the position found from the most of the object there: the union of the frame's
        pieces, or a piece's own position where that came from more voxels (a view fused
        with further views of its instance). The merge makes these pieces one object only
        now: placed apart when associated, they left the instance's sightings of one frame
        apart (docs/benchmarks.md, nineteenth stop). Reads the frames of the absorbed
        segments only: the surviving instance may hold thousands."""
        frames = {d.frame_id for d in self.store.segments.many(sorted(set(absorbed)), ())}
        frames.discard(self.frame.id)
        shared = [
            docs
            for f in sorted(frames)
            if len(docs := self.store.segments.of_instance_in_frame(iid, f)) > 1
        ]
        if not shared:
            return
        ids = sorted(d.id for docs in shared for d in docs)
        voxels = self.descriptors.fetch(self.store, ids, ("voxels",))
        for docs in shared:
            keys = np.unique(np.concatenate([decode_keys(voxels[d.id]["voxels"]) for d in docs]))
            count, position = len(keys), vec(voxel_centres(keys).mean(axis=0))
            for d in docs:
                if d.position is not None and (d.position_voxels or 0) > count:
                    count, position = int(d.position_voxels or 0), d.position
            for d in docs:
                if (d.position_voxels or 0) < count:  # as position_op's condition
                    self._graph.set_position(d.id, position, count, iid, cid)

    def _associate(
        self,
        seg_id: str,
        d: SegmentDescriptor,
        overlaps: list[tuple[Candidate, bool, int, int, int]],
        class_candidates: list[Candidate],
    ) -> tuple[int, int]:
        instance_neighbours, found = self._instance_edges(seg_id, d, overlaps)
        # the object's views here: every candidate of an instance this segment joins
        matched = [
            (c.voxels, self.correction(c.frame_id))
            for c, *_ in overlaps
            if c.instance_id in instance_neighbours
        ] + self._fusion_views(seg_id, instance_neighbours)
        own_view = None if d.top_hidden else (d.dims.height, d.view_depth_m)
        votes: dict[int, list[bool]] = {}  # live class id -> passed, per pair compared
        members: dict[int, list[Candidate]] = {}
        if found is None:  # a part makes no class edges
            votes, members = self._class_pairs(
                seg_id, d, class_candidates, instance_neighbours, own_view
            )
        own = [c for c, *_ in overlaps if c.instance_id in instance_neighbours]
        class_neighbours = self._classes_joined(votes, members, own)
        keys = fused_keys(d.voxels, matched)
        attached = attach_segment(
            self.store,
            map_id=self.frame.map_id,
            segment_id=seg_id,
            height_view=None if found is not None else own_view,  # a part: not its height
            sighting=sighting(self.frame, d, seg_id, voxel_centres(keys).mean(axis=0)),
            instance_neighbours=instance_neighbours,
            class_neighbours=class_neighbours,
            instance_ids=self._instance_ids,
            class_ids=self._class_ids,
            writes=self._graph,
            position_voxels=len(keys),
        )
        # the views whose place this one's overlap confirmed (their ICP correction is then
        # right at the object; another view of the instance may have been aligned badly)
        overlapping = [
            c for c, same, *_ in overlaps if same and c.instance_id in instance_neighbours
        ]
        self._placed.append(
            _Placed(seg_id, keys, overlapping, attached.instance_id, attached.class_id)
        )
        self.stats.new_instances += int(attached.new_instance)
        self.stats.new_classes += int(attached.new_class)
        self.stats.merged_instances += attached.merged_instances
        if attached.absorbed_segments:
            self._absorbed.setdefault(attached.instance_id, []).extend(
                attached.absorbed_segments
            )
        self.stats.merged_classes += attached.merged_classes
        if found is None:
            self._cells[seg_id] = d.cells
            self._shapes[seg_id] = ShapeEntry(
                seg_id, d.dims_tuple, d.view_depth_m, self.frame.stamp.timestamp()
            )
            self._attached.append(
                descriptor_candidate(seg_id, self.frame, d, attached.instance_id, attached.class_id)
            )
        return attached.instance_id, attached.class_id

    def _instance_edges(
        self, seg_id: str, d: SegmentDescriptor,
        overlaps: list[tuple[Candidate, bool, int, int, int]],
    ) -> tuple[set[int], tuple[int, float] | None]:  # fmt: skip
        """The new segment's instance edges with its candidates (Mason 2014 Sec. VI-A:
        voxel overlap after ICP, then appearance and height), recorded: (the instances it
        joins, (instance, inside fraction) when it is a part of one, else None)."""
        instance_neighbours: set[int] = set()
        own_edges: list[dict[str, Any]] = []  # this segment's instance edges, as ``overlaps``
        for c, same, a_in_b, b_in_a, a_voxels in overlaps:
            histogram = gain = None
            if same:  # ... and they must look alike (see INSTANCE_MAX_HISTOGRAM)
                histogram = self.matcher.distance(
                    d.crop, d.pixels_per_metre, c.load_crop, c.pixels_per_metre,
                    key_a=seg_id, key_b=c.id,
                )  # fmt: skip
                shared = min(a_in_b / max(a_voxels, 1), b_in_a / max(len(c.voxels), 1))
                gate = decisions.histogram_gate(shared, self.rules.instance)
                if histogram > gate:  # ... allowing for a change of exposure (MAX_EXPOSURE_GAIN)
                    gain = exposure_gain(d.crop, c.crop)
                    if gain != 1.0:
                        histogram = min(histogram, self._gained_distance(seg_id, d, c, gain))
                # the new view's error as the candidate's object's views scatter
                theirs = self._height_of(c) or decisions.view_height(
                    c.dims[0], c.view_depth_m, self._noise_scale
                )
                view = decisions.view_height(d.dims.height, d.view_depth_m, theirs.scale)
                same = decisions.same_instance(
                    True, histogram, shared,
                    heights=(view, theirs),
                    tops=(d.top_z, c.top_z),
                    # the shorter one's top is not seen: its height is a lower bound
                    lower_top_hidden=d.top_hidden if d.dims.height < c.dims[0] else c.top_hidden,
                    rules=self.rules.instance,
                )  # fmt: skip
            own_edges.append(
                {
                    "kind": INSTANCE,
                    "a": seg_id,
                    "b": c.id,
                    "map_id": self.frame.map_id,
                    "passed": same,
                    "scores": {
                        "a_in_b": a_in_b,
                        "b_in_a": b_in_a,
                        "a_voxels": a_voxels,
                        "b_voxels": int(len(c.voxels)),
                        "tolerance": self.tolerance,
                        "histogram": histogram,
                        "exposure_gain": gain,
                    },
                }
            )
            if same:
                instance_neighbours.add(int(c.instance_id))  # type: ignore[arg-type]
                self.stats.instance_edges += 1
        # ... or is it a part of one of them (INSIDE_FRACTION)? A part is not a view of the
        # whole object: it makes no class edges and is no candidate for later segments (it
        # would push the instance's whole views out of its CANDIDATES_PER_INSTANCE)
        found = None
        if not instance_neighbours and d.unmeasured_around >= PART_MIN_UNMEASURED:
            found = self._part_of(d, overlaps)
        if found is not None:
            # its edge with that instance's candidate sharing the most voxels passes
            instance, fraction = found
            k = max(
                (k for k, row in enumerate(overlaps) if row[0].instance_id == instance),
                key=lambda k: overlaps[k][2],
            )
            own_edges[k]["passed"] = True
            own_edges[k]["scores"].update(inside=fraction, unmeasured_around=d.unmeasured_around)
            instance_neighbours.add(instance)
            self.stats.instance_edges += 1
        self._edges.extend(own_edges)
        return instance_neighbours, found

    def _class_pairs(
        self, seg_id: str, d: SegmentDescriptor, class_candidates: list[Candidate],
        instance_neighbours: set[int], own_view: tuple[float, float] | None,
    ) -> tuple[dict[int, list[bool]], dict[int, list[Candidate]]]:  # fmt: skip
        """The new segment's class pairs (Mason 2014 Sec. VI-B: histogram, dimensions, VFH,
        and heights) with this frame's earlier segments and ``class_candidates``, recorded:
        per live class, whether each pair passed, and the candidates compared."""
        here = [
            c for c in self._attached if self._comparable(c.dims, c.view_depth_m, d, c.flatness)
        ]
        votes: dict[int, list[bool]] = {}  # live class id -> passed, per pair compared
        members: dict[int, list[Candidate]] = {}
        # an object seen too few times to know its height's noise is held to the least
        # noise the sensor shows (decisions.CLASS_PRIOR_SCALE): classes join later, never
        # split, so a pair in doubt waits for more views
        prior = decisions.CLASS_PRIOR_SCALE
        mine = self._height_joined(instance_neighbours, own_view, prior)
        for c in here + class_candidates:
            if c.instance_id in instance_neighbours:
                continue
            scores = class_scores(
                self.matcher,
                seg_id,
                c.id,
                d.crop,
                d.pixels_per_metre,
                d.dims_tuple,
                d.vfh,
                c.load_crop,
                c.pixels_per_metre,
                c.dims,
                c.vfh,
            )
            other = self._height_of(c, prior)
            heights_agree = decisions.same_class_height(mine, other, self.rules.classes)
            passed = self.rules.classes.accepts(scores) and heights_agree
            self.stats.class_pairs += 1
            self._edges.append(
                {
                    "kind": CLASS,
                    "a": seg_id,
                    "b": c.id,
                    "map_id": self.frame.map_id,
                    "passed": passed,
                    "scores": {
                        "histogram": scores.histogram,
                        "dimension_ratio": scores.dimension_ratio,
                        "vfh": scores.vfh,
                        "heights_agree": heights_agree,
                    },
                }
            )
            if passed:
                self.stats.class_edges += 1
            # single linkage needs only the passing pairs' classes (one lookup fewer each)
            wanted = passed or self.rules.classes.min_support is not None
            live = self._live_class(c.class_id) if wanted else None
            if live is not None:
                votes.setdefault(live, []).append(passed)
                members.setdefault(live, []).append(c)
        return votes, members

    def _height_of(self, c: Candidate, prior: float | None = None) -> decisions.Height | None:
        """The height of ``c``'s object as its instance's views agree on it
        (``decisions.consensus_height``); without such views, ``c``'s own if its top was
        seen, else None. ``prior``: the noise scale of views too few to measure their
        own (default: the sensor's, ``decisions.noise_scale``)."""
        prior = self._noise_scale if prior is None else prior
        found = self._graph.resolve("instances", int(c.instance_id)) if c.instance_id else None
        views = (found[1].height_views or []) if found else []
        agreed = self._consensus(views, prior)
        if agreed is not None or c.top_hidden:
            return agreed
        return decisions.view_height(c.dims[0], c.view_depth_m, prior)

    def _height_joined(
        self, instances: set[int], own: tuple[float, float] | None, prior: float
    ) -> decisions.Height | None:
        """The new segment's object's height (``decisions.consensus_height``, ``prior`` as
        there) from the views of the instances it joins and its own (``own``: (height,
        view depth); None when its top is hidden)."""
        views: list[tuple[float, float]] = [] if own is None else [own]
        for iid in sorted(instances):
            found = self._graph.resolve("instances", iid)
            if found is not None:
                views += [tuple(v) for v in found[1].height_views or []]  # type: ignore[misc]
        return self._consensus(views, prior)

    def _consensus(self, views: list[Any], prior: float) -> decisions.Height | None:
        """``decisions.consensus_height``, once per set of views and prior in the frame: an
        instance's height is asked for each of its candidates, for each new segment
        (0.13 ms a call)."""
        key = (tuple((float(h), float(d)) for h, d in views), prior)
        if key not in self._heights:
            self._heights[key] = decisions.consensus_height(key[0], prior)
        return self._heights[key]

    def _live_class(self, class_id: int | None) -> int | None:
        """The class id a (possibly merged) class id now goes by."""
        if not class_id:
            return None
        found = self._graph.resolve("classes", int(class_id))
        return found[0] if found is not None else None

    def _class_votes(self, a: list[Candidate], b: list[Candidate]) -> list[bool]:
        """Passed, per class pair between two groups of members that is compared at all
        (``_comparable``): the evidence for average linkage (``worker.decisions``)."""
        out = []
        for x in a:
            for y in b:
                if x.id == y.id or not self._comparable_pair(x, y):
                    continue
                scores = class_scores(
                    self.matcher, x.id, y.id, x.load_crop, x.pixels_per_metre, x.dims, x.vfh,
                    y.load_crop, y.pixels_per_metre, y.dims, y.vfh,
                )  # fmt: skip
                out.append(self.rules.classes.accepts(scores))
        return out

    def _comparable_pair(self, x: Candidate, y: Candidate) -> bool:
        return decisions.comparable(
            x.dims, x.view_depth_m, x.flatness, y.dims, y.view_depth_m, y.flatness,
            self.rules.classes, fx=self.fx,
        )  # fmt: skip

    def _classes_joined(
        self, votes: dict[int, list[bool]], members: dict[int, list[Candidate]],
        own: list[Candidate],
    ) -> set[int]:  # fmt: skip
        """The classes the new segment joins besides its instance's (``own``: the
        candidates of the instances it joins): those that support it, when the rest of
        the class's members do too (average linkage, ``worker.decisions.choose_classes``);
        a class to be merged with its instance's must be linked to that class as well."""
        rules = self.rules.classes
        backing = {c: v for c, v in votes.items() if decisions.supported(v, rules)}
        if not backing or rules.min_support is None:  # single linkage: all of them
            return set(backing)
        own_classes = {self._live_class(c.class_id) for c in own} - {None}
        keys = sorted(backing)
        linked = {
            (a, b): self._class_votes(members[a], members[b])
            for i, a in enumerate(keys)
            for b in keys[i + 1 :]
        }
        chosen = decisions.choose_classes(backing, linked, rules)
        if not own_classes:
            return chosen
        anchor = [c for c in own if self._live_class(c.class_id) in own_classes]
        return {
            c
            for c in chosen - own_classes
            if decisions.supported(self._class_votes(anchor, members[c]), rules)
        }

    def _part_of(
        self, d: SegmentDescriptor, overlaps: list[tuple[Candidate, bool, int, int, int]]
    ) -> tuple[int, float] | None:
        """(instance, fraction inside) of the instance whose candidates' footprint holds the
        segment (``part_of``), with the candidates' ICP corrections."""
        views: dict[int, list[FootprintView]] = {}
        for c, *_ in overlaps:
            if c.instance_id and c.top_z is not None:
                views.setdefault(int(c.instance_id), []).append(
                    FootprintView(c.hull, c.top_z, self.correction(c.frame_id))
                )
        return part_of(d.voxels, d.top_z, views)

    def _gained_distance(
        self, seg_id: str, d: SegmentDescriptor, c: Candidate, gain: float
    ) -> float:
        """The histogram distance with the new segment's crop brightened by ``gain`` (the
        gained crop is cached under its own key, rounded to 1%)."""
        key = f"{seg_id}@{gain:.2f}"
        crop = with_gain(d.crop, round(gain, 2))
        return self.matcher.distance(
            crop, d.pixels_per_metre, c.load_crop, c.pixels_per_metre, key_a=key, key_b=c.id
        )

    def flush(self) -> None:
        """Write the frame's edges and index its segments in the grid (one bulk each); the
        grid is written last, so a segment becomes a candidate only once it is attached."""
        self.flush_icp()
        self._graph.flush()
        self.store.edges.put_frame(self.frame.id, self.frame.map_id, self._edges)
        self.store.cells.add(self.frame.map_id, self._cells)
        self.store.shapes.add(self.frame.map_id, self._shapes)
        self._edges, self._cells, self._shapes = [], {}, {}
