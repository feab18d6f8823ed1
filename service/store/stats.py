"""Prometheus-style histograms kept in MongoDB, so every process contributes to one view."""

from __future__ import annotations

import math
from typing import Any

from pymongo import UpdateOne
from pymongo.database import Database

#: Upper bounds in seconds of the latency histogram buckets (Prometheus ``le``).
LATENCY_BUCKETS_S = (0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0, 30.0, 60.0, 300.0)


def _bucket_key(bound: float) -> str:
    return "le_" + (f"{bound:g}".replace(".", "_") if math.isfinite(bound) else "inf")


class StatsRepository:
    def __init__(self, db: Database[dict[str, Any]]) -> None:
        self._col = db["stats"]
        self._ensured: set[str] = set()

    def _ensure(self, name: str) -> None:
        """Create the histogram document with zeroed buckets. An upsert with dotted ``$inc``
        paths makes literal "buckets.le_1" keys on nx-27017 0.8.1, so the document must exist
        before the first ``$inc``."""
        if name in self._ensured:
            return
        zeros = {_bucket_key(b): 0 for b in (*LATENCY_BUCKETS_S, math.inf)}
        self._col.update_one(
            {"_id": name},
            {"$setOnInsert": {"count": 0, "sum": 0.0, "buckets": zeros}},
            upsert=True,
        )
        self._ensured.add(name)

    def observe(self, name: str, value_s: float) -> None:
        """Add one observation to histogram ``name`` (one atomic ``$inc``)."""
        self._ensure(name)
        self._col.update_one({"_id": name}, {"$inc": self._increments(value_s)})

    @staticmethod
    def _increments(value_s: float) -> dict[str, float]:
        inc: dict[str, float] = {"count": 1, "sum": float(value_s)}
        for bound in (*LATENCY_BUCKETS_S, math.inf):
            if value_s <= bound:
                inc[f"buckets.{_bucket_key(bound)}"] = 1
        return inc

    def record(self, observations: dict[str, float], counters: dict[str, float]) -> None:
        """Several histogram observations and counter increments in one round trip."""
        ops = []
        for name, value_s in observations.items():
            self._ensure(name)
            ops.append(UpdateOne({"_id": name}, {"$inc": self._increments(value_s)}))
        ops += [
            UpdateOne({"_id": f"counter:{name}"}, {"$inc": {"value": value}}, upsert=True)
            for name, value in counters.items()
            if value
        ]
        if ops:
            self._col.bulk_write(ops, ordered=False)

    def add(self, name: str, value: float) -> None:
        """Add to counter ``name`` (a document of its own: {_id, value})."""
        if value:
            self._col.update_one(
                {"_id": f"counter:{name}"}, {"$inc": {"value": value}}, upsert=True
            )

    def counter(self, name: str) -> float:
        doc = self._col.find_one({"_id": f"counter:{name}"})
        return float(doc["value"]) if doc else 0.0

    def histogram(self, name: str) -> tuple[list[tuple[float, int]], int, float]:
        """Cumulative buckets [(le, count)], total count and sum."""
        doc = self._col.find_one({"_id": name}) or {}
        buckets = doc.get("buckets", {})
        rows = [(b, int(buckets.get(_bucket_key(b), 0))) for b in (*LATENCY_BUCKETS_S, math.inf)]
        return rows, int(doc.get("count", 0)), float(doc.get("sum", 0.0))
