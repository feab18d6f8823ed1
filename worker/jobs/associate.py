"""Association of a frame's new segments with earlier ones (Mason 2014 Sec. VI): candidates
from the spatial grid, hull pre-filter, whole-frame ICP (cached in ``icp_cache``), voxel
overlap -> instance edges; dimension-indexed candidates, histogram/dimension/VFH tests ->
class edges; then the graph update. Runs under the map's lock."""

from __future__ import annotations

import time
import zlib
from collections import OrderedDict
from dataclasses import dataclass, field

import numpy as np

from models.frames import FrameDoc
from service.store import Store
from service.store.edges import CLASS, INSTANCE
from worker.association import (
    DEFAULT_TOLERANCE_VOXELS,
    MAX_DEPTH_DIFFERENCE_M,
    ClassThresholds,
    class_scores,
    voxel_overlap,
)
from worker.descriptors import transform_keys
from worker.jobs.objects import attach_segment
from worker.jobs.records import Candidate, candidate, sighting
from worker.pipeline import SegmentDescriptor
from worker.polygons import expand_hull, hulls_overlap
from worker.registration import IcpParams, register

#: The most recent segments of each nearby instance that are tested for overlap.
CANDIDATES_PER_INSTANCE = 3
#: Localization error the 2-D hull pre-filter allows for (ICP corrects it afterwards).
HULL_SLACK_M = 0.05
#: Class association looks at this many dimension-compatible segments, newest first,
CLASS_CANDIDATES = 80
#: ... and at most this many per other instance.
CLASS_CANDIDATES_PER_INSTANCE = 2


def encode_cloud(points: np.ndarray) -> bytes:
    return zlib.compress(np.asarray(points, dtype="<f4").tobytes(), 1)


def decode_cloud(blob: bytes) -> np.ndarray:
    return np.frombuffer(zlib.decompress(blob), dtype="<f4").reshape(-1, 3)


class FrameClouds:
    """Downsampled ICP clouds of recent frames, kept in memory (a worker sees the same
    neighbouring frames again and again)."""

    def __init__(self, capacity: int = 32) -> None:
        self.capacity = capacity
        self._items: OrderedDict[str, np.ndarray] = OrderedDict()

    def put(self, frame_id: str, cloud: np.ndarray) -> None:
        self._items[frame_id] = cloud
        self._items.move_to_end(frame_id)
        while len(self._items) > self.capacity:
            self._items.popitem(last=False)

    def get(self, store: Store, frame_id: str) -> np.ndarray | None:
        if frame_id in self._items:
            self._items.move_to_end(frame_id)
            return self._items[frame_id]
        frame = store.frames.get(frame_id)
        blob = frame.icp_cloud_blob if frame else None
        if not blob:
            return None
        cloud = decode_cloud(store.blobs.get(blob))
        self.put(frame_id, cloud)
        return cloud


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
        cloud: np.ndarray,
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
        self.tolerance = tolerance
        self._transforms: dict[str, np.ndarray] = {}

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
    def _instance_candidates(self, d: SegmentDescriptor) -> list[Candidate]:
        ids = self.store.cells.lookup(self.frame.map_id, d.cells)
        ids = {i for i in ids if not i.startswith(self.frame.id + ":")}
        found = [candidate(doc) for doc in self.store.segments.many(sorted(ids))]
        grown = expand_hull(d.hull, HULL_SLACK_M)
        near = [c for c in found if c.instance_id is not None and hulls_overlap(grown, c.hull)]
        by_instance: dict[int, list[Candidate]] = {}
        for c in sorted(near, key=lambda c: -c.stamp):
            group = by_instance.setdefault(int(c.instance_id), [])  # type: ignore[arg-type]
            if len(group) < CANDIDATES_PER_INSTANCE:
                group.append(c)
        return [c for group in by_instance.values() for c in group]

    def _class_candidates(self, d: SegmentDescriptor, exclude: set[int]) -> list[Candidate]:
        docs = self.store.segments.class_candidates(
            self.frame.map_id,
            d.dims_tuple,
            self.thresholds.dimension_ratio,
            exclude_instance=None,
            limit=CLASS_CANDIDATES,
        )
        per: dict[int, int] = {}
        out = []
        for doc in docs:
            c = candidate(doc)
            if c.instance_id is None or c.instance_id in exclude:
                continue
            if abs(c.view_depth_m - d.view_depth_m) > MAX_DEPTH_DIFFERENCE_M:
                continue  # Mason 2014 Sec. VI-B: too different in scale to compare
            if per.get(c.instance_id, 0) >= CLASS_CANDIDATES_PER_INSTANCE:
                continue
            per[c.instance_id] = per.get(c.instance_id, 0) + 1
            out.append(c)
        return out

    def associate(self, seg_id: str, d: SegmentDescriptor) -> tuple[int, int]:
        edges = []
        instance_neighbours: set[int] = set()
        candidates = self._instance_candidates(d)
        self.stats.candidates += len(candidates)
        for c in candidates:
            moved = transform_keys(d.voxels, self.correction(c.frame_id))
            target = c.voxels
            same, a_in_b, b_in_a = voxel_overlap(moved, target, tolerance=self.tolerance)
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
                    },
                }
            )
            if same:
                instance_neighbours.add(int(c.instance_id))  # type: ignore[arg-type]
                self.stats.instance_edges += 1
        class_neighbours: set[int] = set()
        for c in self._class_candidates(d, instance_neighbours):
            scores = class_scores(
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
        self.store.edges.upsert_many(edges)
        before_i = self.store.counters.current("instance")
        before_c = self.store.counters.current("class")
        instance_id, class_id, merges = attach_segment(
            self.store,
            map_id=self.frame.map_id,
            segment_id=seg_id,
            sighting=sighting(self.frame, d, seg_id),
            instance_neighbours=instance_neighbours,
            class_neighbours=class_neighbours,
        )
        self.stats.new_instances += int(instance_id > before_i)
        self.stats.new_classes += int(class_id > before_c)
        self.stats.merged_instances += merges["instances"]
        self.stats.merged_classes += merges["classes"]
        self.store.cells.add(self.frame.map_id, seg_id, d.cells)
        return instance_id, class_id
