"""Robots seen by the service (registered on their first frame)."""

from __future__ import annotations

from typing import Any

from pymongo.database import Database

from models.clock import ts, utcnow


class RegistryRepository:
    def __init__(self, db: Database[dict[str, Any]]) -> None:
        self._robots = db["robots"]

    def touch_robot(self, robot_id: str) -> None:
        self._robots.update_one(
            {"_id": robot_id}, {"$setOnInsert": {"created_at": ts(utcnow())}}, upsert=True
        )

    def robot_ids(self) -> list[str]:
        return [doc["_id"] for doc in self._robots.find({}, {"_id": 1}).sort("_id", 1)]
