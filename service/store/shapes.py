"""The dimension index: per map and log-size bucket of (height, width, depth), the ids of
the most recent segments in it. Class association (Mason 2014 Sec. VI-B) only compares
segments whose dimensions are each within a ratio V; looking up the neighbouring buckets by
id keeps that search independent of the size of the map (nx-27017 answers range and
``$in`` queries on secondary fields with a full scan: 220 ms at 50,000 segments).

Each entry also carries the segment's dimensions, viewing depth and stamp, which never change,
so association can drop most incompatible segments before reading any segment document (the
embedded database's cost is per document read: about 0.35 ms). An entry is one string,
"id height width depth view_depth stamp" (ids never hold a space; nx-27017 0.8.1 stores
sub-documents pushed with ``$each`` as JSON text, so they would not round-trip). Entries
written before that are bare ids and are always read."""

from __future__ import annotations

import math
from dataclasses import dataclass
from itertools import product
from typing import Any

from pymongo import UpdateOne
from pymongo.database import Database

from service.store.util import find_ids

#: Bucket width in log-size: one bucket per factor 1/0.84 (the paper's default V).
BUCKET = -math.log(0.84)
SEGMENTS_PER_BUCKET = 16


def bucket(dims: tuple[float, float, float]) -> tuple[int, int, int]:
    return tuple(math.floor(math.log(max(x, 1e-3)) / BUCKET) for x in dims)  # type: ignore[return-value]


def neighbours(dims: tuple[float, float, float], ratio: float) -> list[tuple[int, int, int]]:
    """Buckets that can hold a segment whose dimensions are each within ``ratio``."""
    reach = max(1, math.ceil(-math.log(max(min(ratio, 0.999), 1e-3)) / BUCKET))
    centre = bucket(dims)
    steps = range(-reach, reach + 1)
    return [
        (centre[0] + a, centre[1] + b, centre[2] + c) for a, b, c in product(steps, steps, steps)
    ]


def _id(map_id: str, key: tuple[int, int, int]) -> str:
    return f"{map_id}|{key[0]}|{key[1]}|{key[2]}"


@dataclass(frozen=True)
class ShapeEntry:
    """One indexed segment; ``dims`` and ``view_depth_m`` are None for a bare-id entry."""

    segment_id: str
    dims: tuple[float, float, float] | None = None
    view_depth_m: float | None = None
    stamp: float | None = None


def encode_entry(e: ShapeEntry) -> str:
    """The stored string; floats in full (``repr`` round-trips), so the test made on the
    entry is exactly the one made later on the segment document."""
    assert e.dims is not None and e.view_depth_m is not None and e.stamp is not None
    h, w, d = (float(x) for x in e.dims)
    return f"{e.segment_id} {h!r} {w!r} {d!r} {float(e.view_depth_m)!r} {float(e.stamp)!r}"


def _decode(item: str) -> ShapeEntry:
    parts = item.split(" ")
    if len(parts) != 6:  # a bare id (written before the entries carried their shape)
        return ShapeEntry(parts[0])
    h, w, d, z, t = (float(x) for x in parts[1:])
    return ShapeEntry(parts[0], (h, w, d), z, t)


class ShapeIndexRepository:
    def __init__(self, db: Database[dict[str, Any]]) -> None:
        self._col = db["shape_index"]

    def add(self, map_id: str, segments: dict[str, ShapeEntry]) -> None:
        """Index segments ({segment id: its entry}) in one bulk write."""
        by_bucket: dict[tuple[int, int, int], list[str]] = {}
        for e in segments.values():
            assert e.dims is not None
            by_bucket.setdefault(bucket(e.dims), []).append(encode_entry(e))
        ops = [
            UpdateOne(
                {"_id": _id(map_id, key)},
                {"$push": {"segs": {"$each": items, "$slice": -SEGMENTS_PER_BUCKET}}},
                upsert=True,
            )
            for key, items in by_bucket.items()
        ]
        if ops:
            self._col.bulk_write(ops, ordered=False)

    def lookup(
        self, map_id: str, dims: list[tuple[float, float, float]], ratio: float
    ) -> list[list[ShapeEntry]]:
        """For each of ``dims``, the indexed segments in the buckets that can hold a segment
        whose dimensions are each within ``ratio`` of it (one query for all of them)."""
        wanted = [[_id(map_id, key) for key in neighbours(x, ratio)] for x in dims]
        every = sorted({i for ids in wanted for i in ids})
        if not every:
            return [[] for _ in dims]
        found = {
            doc["_id"]: [_decode(str(item)) for item in doc.get("segs") or []]
            for doc in find_ids(self._col, every, {"segs": 1})
        }
        return [[e for i in ids for e in found.get(i, ())] for ids in wanted]
