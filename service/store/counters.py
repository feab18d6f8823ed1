"""Sequential integer ids per deployment (``class 3``), never reused."""

from __future__ import annotations

from typing import Any

from pymongo import ReturnDocument
from pymongo.database import Database


class CounterRepository:
    def __init__(self, db: Database[dict[str, Any]]) -> None:
        self._col = db["counters"]

    def next(self, name: str, n: int = 1) -> int:
        """Reserve ``n`` consecutive ids and return the first; atomic ``$inc``."""
        doc = self._col.find_one_and_update(
            {"_id": name}, {"$inc": {"seq": n}}, upsert=True, return_document=ReturnDocument.AFTER
        )
        assert doc is not None
        return int(doc["seq"]) - n + 1

    def current(self, name: str) -> int:
        doc = self._col.find_one({"_id": name})
        return int(doc["seq"]) if doc else 0
