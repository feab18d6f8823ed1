"""What batch clustering reads from the store: a map's segments (optionally in a time
window), the evaluated association pairs with their cached scores, operator labels, and
ORB descriptors for visual words."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from service.store import Store
from service.store.edges import CLASS, INSTANCE
from worker.clustering.graph import EdgeSet
from worker.clustering.sweep import Labels

DESCRIPTOR_BATCH = 200


@dataclass
class MapSegments:
    map_id: str
    ids: list[str]
    stamps: np.ndarray
    instance: list[int]  # current ids (active slot)
    class_labels: list[int]

    @property
    def index(self) -> dict[str, int]:
        return {s: i for i, s in enumerate(self.ids)}


def load_segments(
    store: Store, map_id: str, start: float | None = None, end: float | None = None
) -> MapSegments:
    """The map's segments (through the active slot) in time order, within [start, end]."""
    docs = store.segments.for_map(map_id, ("stamp", "instance_id", "class_id"))
    docs = [
        d
        for d in docs
        if (start is None or d.stamp >= start) and (end is None or d.stamp <= end)
    ]
    docs.sort(key=lambda d: (d.stamp, d.id))
    return MapSegments(
        map_id,
        [d.id for d in docs],
        np.array([float(d.stamp) for d in docs]),
        [d.instance_id for d in docs],
        [d.class_id for d in docs],
    )


def load_edges(store: Store, segments: MapSegments) -> EdgeSet:
    """The passed instance edges and every scored class pair among ``segments``."""
    index = segments.index
    instance: list[tuple[int, int]] = []
    pairs: list[tuple[int, int]] = []
    scores: list[tuple[float, float, float]] = []
    heights: list[bool] = []
    for e in store.edges.for_map(segments.map_id):
        a, b = index.get(e.a), index.get(e.b)
        if a is None or b is None:
            continue
        if e.kind == INSTANCE:
            if e.passed:
                instance.append((a, b))
        elif e.kind == CLASS:
            s = e.scores
            h, v, f = s.get("histogram"), s.get("dimension_ratio"), s.get("vfh")
            pairs.append((a, b))
            heights.append(bool(s.get("heights_agree", True)))  # older edges: not tested
            scores.append(
                (
                    float("inf") if h is None else float(h),
                    0.0 if v is None else float(v),
                    float("inf") if f is None else float(f),
                )
            )
    sc = np.array(scores, dtype=np.float64).reshape(-1, 3)
    return EdgeSet(
        len(segments.ids),
        np.array(instance, dtype=np.int64).reshape(-1, 2),
        np.array(pairs, dtype=np.int64).reshape(-1, 2),
        sc[:, 0],
        sc[:, 1],
        sc[:, 2],
        np.array(heights, dtype=bool),
    )


def load_labels(store: Store, segments: MapSegments) -> tuple[Labels, dict[str, list[str]]]:
    """Operator labels of ``segments`` as codes, and the code books (objects, classes)."""
    index = segments.index
    found = store.labels.for_map(segments.map_id)
    rows = [(index[d.segment_id], d.object, d.class_) for d in found if d.segment_id in index]
    rows.sort()
    objects = sorted({r[1] for r in rows})
    classes = sorted({r[2] for r in rows})
    oc = {o: k for k, o in enumerate(objects)}
    cc = {c: k for k, c in enumerate(classes)}
    labels = Labels(
        np.array([r[0] for r in rows], dtype=np.int64),
        np.array([oc[r[1]] for r in rows], dtype=np.int64),
        np.array([cc[r[2]] for r in rows], dtype=np.int64),
    )
    return labels, {"objects": objects, "classes": classes}


def load_orb(store: Store, segment_ids: list[str]) -> list[np.ndarray]:
    """Each segment's ORB descriptors ((n, 32) uint8; empty if it has none)."""
    out: dict[str, np.ndarray] = {}
    for k in range(0, len(segment_ids), DESCRIPTOR_BATCH):
        chunk = segment_ids[k : k + DESCRIPTOR_BATCH]
        for doc in store.segments.many(chunk, ("orb",)):
            raw = doc.orb if doc.has("orb") else None
            out[doc.id] = (
                np.frombuffer(bytes(raw), dtype=np.uint8).reshape(-1, 32)
                if raw
                else np.zeros((0, 32), np.uint8)
            )
    return [out.get(s, np.zeros((0, 32), np.uint8)) for s in segment_ids]
