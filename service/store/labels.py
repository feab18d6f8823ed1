"""Operator ground truth (``labels``): for a segment, the physical object it shows and that
object's class, by name (Mason 2014 Sec. VII: the labels the sweep trains on).
``{_id: segment_id, map_id, object, class, labelled_at}``."""

from __future__ import annotations

from typing import Any

from pymongo import UpdateOne
from pymongo.database import Database

from models.clock import from_ts, ts, utcnow
from models.clustering import LabelPublic


class LabelRepository:
    def __init__(self, db: Database[dict[str, Any]]) -> None:
        self._col = db["labels"]

    def put_many(self, rows: list[tuple[str, str, str, str]]) -> int:
        """(segment_id, map_id, object, class) rows; a segment's later label replaces its
        earlier one."""
        now = ts(utcnow())
        ops = [
            UpdateOne(
                {"_id": sid},
                {"$set": {"map_id": m, "object": o, "class": c, "labelled_at": now}},
                upsert=True,
            )
            for sid, m, o, c in rows
        ]
        for k in range(0, len(ops), 1000):
            self._col.bulk_write(ops[k : k + 1000], ordered=False)
        return len(ops)

    def for_map(self, map_id: str) -> list[LabelPublic]:
        return [_label(d) for d in self._col.find({"map_id": map_id})]

    def page(self, *, map_id: str | None, limit: int, after: str | None) -> list[LabelPublic]:
        query: dict[str, Any] = {}
        if map_id is not None:
            query["map_id"] = map_id
        if after is not None:
            query["_id"] = {"$gt": after}
        return [_label(d) for d in self._col.find(query).sort("_id", 1).limit(limit)]


def _label(doc: dict[str, Any]) -> LabelPublic:
    return LabelPublic.model_validate({
        "segment_id": doc["_id"], "map_id": doc["map_id"], "object": doc["object"],
        "class": doc["class"], "labelled_at": from_ts(doc["labelled_at"]),
    })  # fmt: skip
