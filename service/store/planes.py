"""The global supporting-plane state of each map (``planes``). Plane documents:
``{_id: int, map_id, height, anchor [x, y] (where the plane is at ``height``; null on
planes written before anchors: level), normal [3], hull [[x, y]...], area, support,
observations, is_floor, merged_into (0 = live)}``."""

from __future__ import annotations

from typing import Any

from pymongo import UpdateOne
from pymongo.database import Database

from models.clock import ts, utcnow
from models.world import PlaneDoc, PlanePublic

PLANE_FIELDS = (
    "height",
    "anchor",
    "normal",
    "hull",
    "area",
    "support",
    "observations",
    "is_floor",
)


class PlaneRepository:
    def __init__(self, db: Database[dict[str, Any]]) -> None:
        self._col = db["planes"]

    def for_map(self, map_id: str) -> list[PlaneDoc]:
        """Live planes (not merged into another) of a map, by id."""
        docs = self._col.find({"map_id": map_id, "merged_into": 0})
        # not sort("_id"): text order on nx
        return sorted((PlaneDoc.from_mongo(d) for d in docs), key=lambda p: p.id)

    def save(self, map_id: str, planes: list[PlaneDoc], merged: dict[int, int]) -> None:
        """Write new or grown planes and record merges (``merged[old] = survivor``) in one
        bulk write."""
        now = ts(utcnow())
        ops = [
            UpdateOne(
                {"_id": p.id},
                {
                    "$set": {
                        "map_id": map_id,
                        "merged_into": 0,
                        "updated_at": now,
                        **{k: getattr(p, k) for k in PLANE_FIELDS},
                        "is_floor": 1 if p.is_floor else 0,
                    },
                    "$setOnInsert": {"created_at": now},
                },
                upsert=True,
            )
            for p in planes
        ]
        ops += [
            UpdateOne({"_id": old}, {"$set": {"merged_into": new, "updated_at": now}})
            for old, new in merged.items()
        ]
        if ops:
            self._col.bulk_write(ops, ordered=True)

    def resolve(self, plane_id: int) -> int:
        """The live plane a (possibly merged) plane id now belongs to."""
        for _ in range(100):
            doc = self._col.find_one({"_id": plane_id}, {"merged_into": 1})
            if doc is None or not doc.get("merged_into"):
                return plane_id
            plane_id = int(doc["merged_into"])
        return plane_id

    def public(self, map_id: str) -> list[PlanePublic]:
        return [p.to_public(map_id) for p in self.for_map(map_id)]
