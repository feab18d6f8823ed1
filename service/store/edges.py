"""Segment-segment edges of the association graph with their scores (``edges``): every
evaluated pair is kept, passing or not, so reclustering with new thresholds reuses them."""

from __future__ import annotations

from typing import Any

from pymongo import UpdateOne
from pymongo.database import Database

from service.store.util import ts, utcnow

INSTANCE = "instance"
CLASS = "class"


def edge_id(kind: str, a: str, b: str) -> str:
    first, second = sorted((a, b))
    return f"{kind}|{first}|{second}"


class EdgeRepository:
    def __init__(self, db: Database[dict[str, Any]]) -> None:
        self._col = db["edges"]

    def upsert_many(self, edges: list[dict[str, Any]]) -> None:
        """Edges ``{kind, a, b, map_id, passed, scores, params}``; idempotent by (kind, a, b)."""
        now = ts(utcnow())
        ops = []
        for e in edges:
            a, b = sorted((e["a"], e["b"]))
            body = {**e, "a": a, "b": b, "passed": 1 if e["passed"] else 0, "updated_at": now}
            ops.append(UpdateOne({"_id": edge_id(e["kind"], a, b)}, {"$set": body}, upsert=True))
        if ops:
            self._col.bulk_write(ops, ordered=False)

    def for_segment(self, segment_id: str, kind: str | None = None) -> list[dict[str, Any]]:
        """Edges of a segment (two indexed queries; ``$or`` scans on nx-27017)."""
        found = list(self._col.find({"a": segment_id})) + list(self._col.find({"b": segment_id}))
        return [e for e in found if kind is None or e["kind"] == kind]

    def for_map(self, map_id: str, kind: str | None = None) -> list[dict[str, Any]]:
        query: dict[str, Any] = {"map_id": map_id}
        if kind:
            query["kind"] = kind
        return list(self._col.find(query, {"updated_at": 0}))

    def count(self, **query: Any) -> int:
        return self._col.count_documents(query)
