"""The global supporting-plane state of each map (``planes``). Plane documents:
``{_id: int, map_id, height, anchor [x, y] (where the plane is at ``height``; null on
planes written before anchors: level), normal [3], hull [[x, y]...], area, support,
observations, is_floor, merged_into (0 = live)}``."""

from __future__ import annotations

from typing import Any

from pymongo import UpdateOne
from pymongo.database import Database

from models.clock import ts, utcnow
from models.common import Vec3
from models.world import PlanePublic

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

    def for_map(self, map_id: str) -> list[dict[str, Any]]:
        """Live planes (not merged into another) of a map, by id."""
        docs = self._col.find({"map_id": map_id, "merged_into": 0})
        return sorted(docs, key=lambda d: int(d["_id"]))  # not sort("_id"): text order on nx

    def save(self, map_id: str, planes: list[dict[str, Any]], merged: dict[int, int]) -> None:
        """Write new or grown planes (documents with ``_id`` and PLANE_FIELDS) and record
        merges (``merged[old] = survivor``) in one bulk write."""
        now = ts(utcnow())
        ops = [
            UpdateOne(
                {"_id": p["_id"]},
                {
                    "$set": {
                        "map_id": map_id,
                        "merged_into": 0,
                        "updated_at": now,
                        **{k: p.get(k) for k in PLANE_FIELDS},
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
        return [
            PlanePublic(
                plane_id=doc["_id"],
                map_id=map_id,
                height=doc["height"],
                anchor=doc.get("anchor"),
                normal=Vec3(x=doc["normal"][0], y=doc["normal"][1], z=doc["normal"][2]),
                hull=doc["hull"],
                area=doc["area"],
                is_floor=bool(doc.get("is_floor")),
                observations=doc.get("observations", 1),
            )
            for doc in self.for_map(map_id)
        ]
