"""Association of a frame's new segments with earlier ones (Mason 2014 Sec. VI): candidates
from the spatial grid, hull pre-filter, whole-frame ICP (cached in ``icp_cache``), voxel
overlap -> instance edges; dimension-indexed candidates, histogram/dimension/VFH tests ->
class edges; then the graph update. Runs under the map's lock."""

from __future__ import annotations

import time
import zlib
from collections import OrderedDict
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from models.frames import FrameDoc
from service.store import Store
from service.store.edges import CLASS, INSTANCE
from service.store.segments import SELECTION_FIELDS
from worker.association import (
    DEFAULT_TOLERANCE_VOXELS,
    INSTANCE_MAX_HISTOGRAM,
    MAX_DEPTH_DIFFERENCE_M,
    ClassThresholds,
    HistogramMatcher,
    class_scores,
    dimension_ratio,
    voxel_overlap,
)
from worker.descriptors import transform_keys
from worker.jobs.objects import attach_segment
from worker.jobs.records import Candidate, candidate, descriptor_candidate, sighting
from worker.pipeline import SegmentDescriptor
from worker.polygons import expand_hull, hulls_overlap
from worker.registration import IcpParams, PreparedCloud, register

#: The most recent segments of each nearby instance that are tested for overlap.
CANDIDATES_PER_INSTANCE = 3
#: Localization error the 2-D hull pre-filter allows for (ICP corrects it afterwards).
HULL_SLACK_M = 0.05
#: Frames aligned with ICP per new frame (the rest use the localization poses).
MAX_ICP_FRAMES = 2
#: Class association looks at this many dimension-compatible segments, newest first,
CLASS_CANDIDATES = 80
#: ... and at most this many per other instance.
CLASS_CANDIDATES_PER_INSTANCE = 2


def encode_cloud(points: np.ndarray) -> bytes:
    return zlib.compress(np.asarray(points, dtype="<f4").tobytes(), 1)


def decode_cloud(blob: bytes) -> np.ndarray:
    return np.frombuffer(zlib.decompress(blob), dtype="<f4").reshape(-1, 3)


class FrameClouds:
    """ICP clouds of recent frames, prepared (downsampled, normals) once and kept in memory:
    a worker aligns new frames with the same neighbouring frames again and again."""

    def __init__(self, params: IcpParams, capacity: int = 48) -> None:
        self.params = params
        self.capacity = capacity
        self._items: OrderedDict[str, PreparedCloud] = OrderedDict()

    def put(self, frame_id: str, cloud: np.ndarray) -> PreparedCloud:
        prepared = PreparedCloud(cloud, self.params)
        self._items[frame_id] = prepared
        self._items.move_to_end(frame_id)
        while len(self._items) > self.capacity:
            self._items.popitem(last=False)
        return prepared

    def get(self, store: Store, frame_id: str) -> PreparedCloud | None:
        if frame_id in self._items:
            self._items.move_to_end(frame_id)
            return self._items[frame_id]
        frame = store.frames.get(frame_id)
        blob = frame.icp_cloud_blob if frame else None
        if not blob:
            return None
        return self.put(frame_id, decode_cloud(store.blobs.get(blob)))


@dataclass
class AssociationStats:
    candidates: int = 0
    icp_runs: int = 0
    icp_cache_hits: int = 0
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
        cloud: PreparedCloud,
        centres: np.ndarray,
        *,
        thresholds: ClassThresholds,
        icp: IcpParams,
        clouds: FrameClouds,
        tolerance: int = DEFAULT_TOLERANCE_VOXELS,
    ) -> None:
        self.store = store
        self.frame = frame
        self.cloud = cloud
        self.centres = centres  # the new frame's segment centroids: ICP looks around them
        self.thresholds = thresholds
        self.icp = icp
        self.clouds = clouds
        self.stats = AssociationStats()
        self.matcher = HistogramMatcher()
        self.tolerance = tolerance
        self._transforms: dict[str, np.ndarray] = {}
        self._aligned = 0
        self._edges: list[dict[str, Any]] = []
        self._cells: dict[str, list[int]] = {}
        self._shapes: dict[str, tuple[float, float, float]] = {}
        self._attached: list[Candidate] = []  # this frame's segments, once attached

    # -- ICP -------------------------------------------------------------------------------
    def correction(self, other_frame: str) -> np.ndarray:
        """4x4 moving this frame's map-frame points onto ``other_frame``'s (Mason VI-A)."""
        if other_frame in self._transforms:
            return self._transforms[other_frame]
        key = self.icp.key()
        cached = self.store.icp_cache.get(self.frame.id, other_frame, key)
        if cached is not None:
            self.stats.icp_cache_hits += 1
            transform = np.asarray(cached["transform"], dtype=np.float64).reshape(4, 4)
            if cached["source"] != self.frame.id:
                transform = np.linalg.inv(transform)
            if not cached.get("accepted"):
                transform = np.eye(4)
        else:
            target = self.clouds.get(self.store, other_frame)
            if target is None:
                return np.eye(4)
            start = time.perf_counter()
            result = register(self.cloud, target, self.icp, centres=self.centres)
            seconds = time.perf_counter() - start
            self.stats.icp_seconds += seconds
            self.stats.icp_runs += 1
            self.store.icp_cache.put(
                self.frame.id,
                other_frame,
                key,
                transform=result.transform.reshape(-1).tolist(),
                fitness=result.fitness,
                rmse=result.rmse,
                accepted=result.accepted,
                seconds=seconds,
            )
            transform = result.transform
        self._transforms[other_frame] = transform
        return transform

    # -- per segment ---------------------------------------------------------------------
    def _fetch(self, chosen: list[dict[str, Any]], fields: tuple[str, ...]) -> list[Candidate]:
        """The chosen candidates with the descriptor ``fields`` (others load on demand)."""
        docs = {
            d["_id"]: d
            for d in self.store.segments.many(
                [c["_id"] for c in chosen], (*SELECTION_FIELDS, "pixels_per_metre", *fields)
            )  # fmt: skip
        }
        return [candidate(docs[c["_id"]], self.store) for c in chosen if c["_id"] in docs]

    def _instance_candidates(self, d: SegmentDescriptor) -> list[Candidate]:
        """Earlier segments in the same place (Mason VI-A): from the grid cells, kept if
        their 2-D hulls overlap (with slack for localization), the most recent few of each
        nearby instance."""
        ids = self.store.cells.lookup(self.frame.map_id, d.cells)
        ids = {i for i in ids if not i.startswith(self.frame.id + ":")}
        light = self.store.segments.many(sorted(ids), SELECTION_FIELDS)
        grown = expand_hull(d.hull, HULL_SLACK_M)
        near = [
            c
            for c in light
            if c.get("instance_id") and hulls_overlap(grown, np.asarray(c["hull"], dtype=float))
        ]
        per: dict[int, int] = {}
        chosen = []
        for c in sorted(near, key=lambda c: -c["stamp"]):
            iid = int(c["instance_id"])
            if per.get(iid, 0) < CANDIDATES_PER_INSTANCE:
                per[iid] = per.get(iid, 0) + 1
                chosen.append(c)
        return self._fetch(chosen, ("voxels",))

    def _class_candidates(self, d: SegmentDescriptor, exclude: set[int]) -> list[Candidate]:
        """Segments of other instances whose height, width and depth are each within the
        ratio V (from the dimension index, plus this frame's segments attached so far),
        newest first, at most a few per instance; pairs viewed at depths more than 1 m
        apart are skipped (Mason VI-B: too different in scale to compare)."""
        ratio = self.thresholds.dimension_ratio
        ids = self.store.shapes.lookup(self.frame.map_id, d.dims_tuple, ratio)
        light = self.store.segments.many(sorted(ids), SELECTION_FIELDS)
        light.sort(key=lambda c: -c["stamp"])
        per: dict[int, int] = {}
        chosen = []
        for c in light:
            iid = c.get("instance_id")
            dims = (c["dims"]["height"], c["dims"]["width"], c["dims"]["depth"])
            if not iid or iid in exclude or dimension_ratio(dims, d.dims_tuple) < ratio:
                continue
            if abs(float(c["view_depth_m"]) - d.view_depth_m) > MAX_DEPTH_DIFFERENCE_M:
                continue
            if per.get(iid, 0) >= CLASS_CANDIDATES_PER_INSTANCE or len(chosen) >= CLASS_CANDIDATES:
                continue
            per[iid] = per.get(iid, 0) + 1
            chosen.append(c)
        here = [
            c for c in self._attached
            if c.instance_id not in exclude and dimension_ratio(c.dims, d.dims_tuple) >= ratio
            and abs(c.view_depth_m - d.view_depth_m) <= MAX_DEPTH_DIFFERENCE_M
        ]  # fmt: skip
        return here + self._fetch(chosen, ("crop_png", "vfh"))

    def plan_icp(self, candidates: list[Candidate]) -> None:
        """Align with at most MAX_ICP_FRAMES earlier frames per new frame: those holding
        the most candidates (then the newest). Candidates in other frames are compared
        with the localization poses alone (the voxel tolerance absorbs part of the error)."""
        counts: dict[str, tuple[int, float]] = {}
        for c in candidates:
            n, stamp = counts.get(c.frame_id, (0, 0.0))
            counts[c.frame_id] = (n + 1, max(stamp, c.stamp))
        ranked = sorted(counts, key=lambda f: (-counts[f][0], -counts[f][1]))
        for frame_id in ranked:
            if frame_id in self._transforms:
                continue
            if self._aligned >= MAX_ICP_FRAMES:
                self._transforms.setdefault(frame_id, np.eye(4))
            else:
                self.correction(frame_id)
                self._aligned += 1

    def associate(self, seg_id: str, d: SegmentDescriptor) -> tuple[int, int]:
        edges = []
        instance_neighbours: set[int] = set()
        candidates = self._instance_candidates(d)
        self.stats.candidates += len(candidates)
        self.plan_icp(candidates)
        for c in candidates:
            moved = transform_keys(d.voxels, self.correction(c.frame_id))
            target = c.voxels
            same, a_in_b, b_in_a = voxel_overlap(moved, target, tolerance=self.tolerance)
            histogram = None
            if same:  # ... and they must look alike (see INSTANCE_MAX_HISTOGRAM)
                histogram = self.matcher.distance(
                    d.crop,
                    d.pixels_per_metre,
                    c.crop,
                    c.pixels_per_metre,
                    key_a=seg_id,
                    key_b=c.id,
                )
                same = histogram <= INSTANCE_MAX_HISTOGRAM
            edges.append(
                {
                    "kind": INSTANCE,
                    "a": seg_id,
                    "b": c.id,
                    "map_id": self.frame.map_id,
                    "passed": same,
                    "scores": {
                        "a_in_b": a_in_b,
                        "b_in_a": b_in_a,
                        "a_voxels": int(len(moved)),
                        "b_voxels": int(len(target)),
                        "tolerance": self.tolerance,
                        "histogram": histogram,
                    },
                }
            )
            if same:
                instance_neighbours.add(int(c.instance_id))  # type: ignore[arg-type]
                self.stats.instance_edges += 1
        class_neighbours: set[int] = set()
        for c in self._class_candidates(d, instance_neighbours):
            scores = class_scores(
                self.matcher,
                seg_id,
                c.id,
                d.crop,
                d.pixels_per_metre,
                d.dims_tuple,
                d.vfh,
                c.crop,
                c.pixels_per_metre,
                c.dims,
                c.vfh,
            )
            passed = self.thresholds.accepts(scores)
            self.stats.class_pairs += 1
            edges.append(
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
                    },
                }
            )
            if passed:
                class_neighbours.add(int(c.class_id))  # type: ignore[arg-type]
                self.stats.class_edges += 1
        self._edges += edges
        attached = attach_segment(
            self.store,
            map_id=self.frame.map_id,
            segment_id=seg_id,
            sighting=sighting(self.frame, d, seg_id),
            instance_neighbours=instance_neighbours,
            class_neighbours=class_neighbours,
        )
        self.stats.new_instances += int(attached.new_instance)
        self.stats.new_classes += int(attached.new_class)
        self.stats.merged_instances += attached.merged_instances
        self.stats.merged_classes += attached.merged_classes
        self._cells[seg_id] = d.cells
        self._shapes[seg_id] = d.dims_tuple
        self._attached.append(
            descriptor_candidate(seg_id, self.frame, d, attached.instance_id, attached.class_id)
        )
        return attached.instance_id, attached.class_id

    def flush(self) -> None:
        """Write the frame's edges and index its segments in the grid (one bulk each); the
        grid is written last, so a segment becomes a candidate only once it is attached."""
        self.store.edges.upsert_many(self._edges)
        self.store.cells.add(self.frame.map_id, self._cells)
        self.store.shapes.add(self.frame.map_id, self._shapes)
        self._edges, self._cells, self._shapes = [], {}, {}
