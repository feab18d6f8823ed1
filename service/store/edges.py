"""The association graph's evaluated pairs with their scores (``edges``), one document per
frame: ``{_id: frame_id, map_id, edges: [{kind, a, b, passed, scores}]}``. Every evaluated
pair is kept, passing or not, so reclustering with new thresholds reuses the scores; one
document per frame is one write (nx-27017 applies a bulk write op by op, ~1 ms each)."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

from pymongo.database import Database

from models.association import EdgeDoc
from models.clock import ts, utcnow

INSTANCE = "instance"
CLASS = "class"


class EdgeRepository:
    def __init__(self, db: Database[dict[str, Any]]) -> None:
        self._col = db["edges"]

    def put_frame(self, frame_id: str, map_id: str, edges: list[dict[str, Any]]) -> None:
        """The edges evaluated while associating a frame (replacing any earlier attempt's)."""
        body = [{**e, "passed": 1 if e["passed"] else 0} for e in edges]
        self._col.update_one(
            {"_id": frame_id},
            {"$set": {"map_id": map_id, "edges": body, "updated_at": ts(utcnow())}},
            upsert=True,
        )

    def for_map(self, map_id: str, kind: str | None = None) -> Iterator[EdgeDoc]:
        """Every evaluated pair of a map (``map_id`` is indexed)."""
        for doc in self._col.find({"map_id": map_id}, {"edges": 1}):
            for e in doc.get("edges") or []:
                if kind is None or e["kind"] == kind:
                    yield EdgeDoc.from_mongo(e)

    def for_frame(self, frame_id: str) -> list[EdgeDoc]:
        """The pairs evaluated while associating the frame."""
        doc = self._col.find_one({"_id": frame_id}, {"edges": 1})
        return [EdgeDoc.from_mongo(e) for e in doc.get("edges") or []] if doc else []
