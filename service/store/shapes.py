"""The dimension index: per map and log-size bucket of (height, width, depth), the ids of
the most recent segments in it. Class association (Mason 2014 Sec. VI-B) only compares
segments whose dimensions are each within a ratio V; looking up the neighbouring buckets by
id keeps that search independent of the size of the map (nx-27017 answers range and
``$in`` queries on secondary fields with a full scan: 220 ms at 50,000 segments)."""

from __future__ import annotations

import math
from itertools import product
from typing import Any

from pymongo import UpdateOne
from pymongo.database import Database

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


class ShapeIndexRepository:
    def __init__(self, db: Database[dict[str, Any]]) -> None:
        self._col = db["shape_index"]

    def add(self, map_id: str, segments: dict[str, tuple[float, float, float]]) -> None:
        """Index segments ({segment id: (height, width, depth)}) in one bulk write."""
        by_bucket: dict[tuple[int, int, int], list[str]] = {}
        for segment_id, dims in segments.items():
            by_bucket.setdefault(bucket(dims), []).append(segment_id)
        ops = [
            UpdateOne(
                {"_id": _id(map_id, key)},
                {"$push": {"segs": {"$each": ids, "$slice": -SEGMENTS_PER_BUCKET}}},
                upsert=True,
            )
            for key, ids in by_bucket.items()
        ]
        if ops:
            self._col.bulk_write(ops, ordered=False)

    def lookup(self, map_id: str, dims: tuple[float, float, float], ratio: float) -> set[str]:
        ids = [_id(map_id, key) for key in neighbours(dims, ratio)]
        found: set[str] = set()
        for doc in self._col.find({"_id": {"$in": ids}}, {"segs": 1}):
            found.update(doc.get("segs") or [])
        return found
