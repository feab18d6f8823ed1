"""Maps: registration on first frame, per-map pipeline settings, named regions."""

from __future__ import annotations

from typing import Any

from pymongo.database import Database

from models.clock import from_ts, ts, utcnow
from models.world import MapPublic, MapSettings, RegionIn, RegionPublic


def point_in_polygon(x: float, y: float, polygon: list[list[float]]) -> bool:
    """Even-odd rule; the polygon need not be convex."""
    inside = False
    n = len(polygon)
    for i in range(n):
        x1, y1 = polygon[i]
        x2, y2 = polygon[(i + 1) % n]
        if (y1 > y) != (y2 > y) and x < x1 + (y - y1) * (x2 - x1) / (y2 - y1):
            inside = not inside
    return inside


class MapRepository:
    def __init__(self, db: Database[dict[str, Any]]) -> None:
        self._maps = db["maps"]
        self._regions = db["regions"]
        self._region_cache: dict[str, list[RegionPublic]] = {}

    def touch(self, map_id: str) -> None:
        self._maps.update_one(
            {"_id": map_id}, {"$setOnInsert": {"created_at": ts(utcnow())}}, upsert=True
        )

    def ids(self) -> list[str]:
        return [doc["_id"] for doc in self._maps.find({}, {"_id": 1}).sort("_id", 1)]

    def get(self, map_id: str) -> MapPublic | None:
        doc = self._maps.find_one({"_id": map_id})
        if doc is None:
            return None
        created = doc.get("created_at")
        return MapPublic(
            map_id=map_id,
            created_at=from_ts(created) if created is not None else None,
            settings=MapSettings(**(doc.get("settings") or {})),
        )

    def settings(self, map_id: str) -> MapSettings:
        doc = self._maps.find_one({"_id": map_id}, {"settings": 1})
        return MapSettings(**((doc or {}).get("settings") or {}))

    def put_settings(self, map_id: str, settings: MapSettings) -> None:
        self._maps.update_one(
            {"_id": map_id},
            {
                "$set": {"settings": settings.model_dump()},
                "$setOnInsert": {"created_at": ts(utcnow())},
            },
            upsert=True,
        )

    # -- regions -------------------------------------------------------------------------
    def put_region(self, map_id: str, name: str, region: RegionIn) -> RegionPublic:
        doc = {"map_id": map_id, "name": name, **region.model_dump()}
        self._regions.update_one(
            {"_id": f"{map_id}|{name}"}, {"$set": {**doc, "updated_at": ts(utcnow())}}, upsert=True
        )
        self._region_cache.pop(map_id, None)
        return RegionPublic(**doc)

    def delete_region(self, map_id: str, name: str) -> bool:
        self._region_cache.pop(map_id, None)
        return self._regions.delete_one({"_id": f"{map_id}|{name}"}).deleted_count == 1

    def regions(self, map_id: str) -> list[RegionPublic]:
        return [
            RegionPublic.model_validate(
                {k: d.get(k) for k in ("map_id", "name", "polygon", "z_min", "z_max")}
            )
            for d in self._regions.find({"map_id": map_id}).sort("_id", 1)
        ]

    def region_at(
        self, map_id: str, x: float, y: float, z: float, *, cached: bool = False
    ) -> str | None:  # noqa: E501
        """Name of the first region (by name) containing the point, or None."""
        regions = self._region_cache.get(map_id) if cached else None
        if regions is None:
            regions = self.regions(map_id)
            self._region_cache[map_id] = regions
        for region in regions:
            if region.z_min is not None and z < region.z_min:
                continue
            if region.z_max is not None and z > region.z_max:
                continue
            if point_in_polygon(x, y, region.polygon):
                return region.name
        return None
