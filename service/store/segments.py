"""Segments: per-frame object candidates with their current instance and class (0 until
association has run: not null, see objects.LIVE). Documents are built by the worker (see
worker/jobs/records.py).

The descriptors (voxel set, crop, VFH, ORB, points) live in ``segment_descriptors`` under
the same id: nx-27017 reads a whole stored document even for a projection, so keeping
``segments`` small makes every query on it (candidates, history, last-seen) cheaper.
Measured: fetching 60 candidates with descriptors inline took 30 ms, light 4 ms."""

from __future__ import annotations

from typing import Any

from pymongo import UpdateOne
from pymongo.database import Database

#: Light fields that choose candidates, before their descriptors are fetched.
SELECTION_FIELDS = ("frame_id", "stamp", "instance_id", "class_id", "hull", "dims", "view_depth_m")
#: Fields association reads from the chosen candidate segments.
ASSOCIATION_FIELDS = (
    "frame_id",
    "stamp",
    "instance_id",
    "class_id",
    "voxels",
    "hull",
    "dims",
    "view_depth_m",
    "crop",
    "pixels_per_metre",
    "vfh",
    "centroid",
    "pixel_count",
)
#: Fields a sighting is built from.
SIGHTING_FIELDS = {
    "frame_id": 1,
    "stamp": 1,
    "map_id": 1,
    "centroid": 1,
    "plane_id": 1,
    "instance_id": 1,
    "class_id": 1,
}
#: Fields of the public view (everything but descriptors).
#: Fields stored in ``segment_descriptors``.
DESCRIPTOR_FIELDS = ("voxels", "vfh", "crop", "crop_png", "orb", "orb_xy", "color_hist", "ply")
PUBLIC_EXCLUDE = {"cells": 0}


class SegmentRepository:
    def __init__(self, db: Database[dict[str, Any]]) -> None:
        self._col = db["segments"]
        self._descriptors = db["segment_descriptors"]

    def upsert_many(self, docs: list[dict[str, Any]]) -> None:
        """Write segments by id; re-running a frame rewrites the same documents, keeping any
        instance/class already assigned. Descriptors go to their own collection first, so
        a segment never exists without them."""
        heavy = [
            UpdateOne(
                {"_id": d["_id"]},
                {"$set": {k: d[k] for k in DESCRIPTOR_FIELDS if k in d}},
                upsert=True,
            )
            for d in docs
        ]
        if heavy:
            self._descriptors.bulk_write(heavy, ordered=True)
        docs = [{k: v for k, v in d.items() if k not in DESCRIPTOR_FIELDS} for d in docs]
        ops = [
            UpdateOne(
                {"_id": d["_id"]},
                {
                    "$set": {
                        k: v for k, v in d.items() if k not in ("_id", "instance_id", "class_id")
                    },
                    "$setOnInsert": {"instance_id": 0, "class_id": 0},
                },
                upsert=True,
            )
            for d in docs
        ]
        if ops:
            self._col.bulk_write(ops, ordered=True)

    def get(self, segment_id: str, *, public: bool = False) -> dict[str, Any] | None:
        """A segment; with its descriptors unless ``public``."""
        doc = self._col.find_one({"_id": segment_id}, PUBLIC_EXCLUDE if public else None)
        if doc is None or public:
            return doc
        return {**(self._descriptors.find_one({"_id": segment_id}) or {}), **doc}

    def descriptor(self, segment_id: str, field: str) -> Any:
        doc = self._descriptors.find_one({"_id": segment_id}, {field: 1})
        return None if doc is None else doc.get(field)

    def by_frame(self, frame_id: str, *, public: bool = True) -> list[dict[str, Any]]:
        projection = PUBLIC_EXCLUDE if public else None
        return list(self._col.find({"frame_id": frame_id}, projection).sort("index", 1))

    def many(
        self, ids: list[str], fields: tuple[str, ...] = ASSOCIATION_FIELDS
    ) -> list[dict[str, Any]]:
        """Segments by id with ``fields`` (descriptor fields joined in when asked for)."""
        if not ids:
            return []
        light = [f for f in fields if f not in DESCRIPTOR_FIELDS]
        docs = list(self._col.find({"_id": {"$in": ids}}, {f: 1 for f in light}))
        heavy = [f for f in fields if f in DESCRIPTOR_FIELDS]
        if heavy and docs:
            extra = {
                d["_id"]: d
                for d in self._descriptors.find(
                    {"_id": {"$in": [d["_id"] for d in docs]}}, {f: 1 for f in heavy}
                )
            }
            docs = [{**extra.get(d["_id"], {}), **d} for d in docs]
        return docs

    def set_graph(self, segment_id: str, instance_id: int, class_id: int) -> None:
        self._col.update_one(
            {"_id": segment_id}, {"$set": {"instance_id": instance_id, "class_id": class_id}}
        )

    # Updates go id by id: an equality on an indexed field is fast on every backend, a
    # ``$in`` scans on nx-27017.
    def reassign_instances(self, old_ids: list[int], instance_id: int) -> None:
        for old in old_ids:
            self._col.update_many({"instance_id": old}, {"$set": {"instance_id": instance_id}})

    def reassign_classes(self, old_ids: list[int], class_id: int) -> None:
        for old in old_ids:
            self._col.update_many({"class_id": old}, {"$set": {"class_id": class_id}})

    def set_class_of_instances(self, instance_ids: list[int], class_id: int) -> None:
        for iid in instance_ids:
            self._col.update_many({"instance_id": iid}, {"$set": {"class_id": class_id}})

    def history(
        self,
        *,
        field: str,
        value: int,
        start: float | None,
        end: float | None,
        limit: int,
        after: tuple[float, str] | None = None,
    ) -> list[dict[str, Any]]:
        """Sightings of an instance or class (``field`` instance_id/class_id), time-ordered."""
        query: dict[str, Any] = {field: value}
        stamp: dict[str, float] = {}
        if start is not None:
            stamp["$gte"] = start
        if end is not None:
            stamp["$lte"] = end
        if after is not None:
            stamp["$gte"] = max(stamp.get("$gte", after[0]), after[0])
        if stamp:
            query["stamp"] = stamp
        docs = list(
            self._col.find(query, SIGHTING_FIELDS)
            .sort([("stamp", 1), ("_id", 1)])
            .limit(limit + 50)
        )
        if after is not None:
            docs = [d for d in docs if (d["stamp"], d["_id"]) > after]
        return docs[:limit]

    def exemplars(self, field: str, value: int, n: int = 5) -> list[str]:
        """The largest segments of an instance or class."""
        cursor = self._col.find({field: value}, {"_id": 1}).sort("pixel_count", -1).limit(n)
        return [d["_id"] for d in cursor]

    def last_before(self, instance_id: int, before: float) -> dict[str, Any] | None:
        """An instance's last segment at or before ``before``."""
        cursor = (
            self._col.find({"instance_id": instance_id, "stamp": {"$lte": before}}, SIGHTING_FIELDS)
            .sort("stamp", -1)
            .limit(1)
        )
        return next(iter(cursor), None)

    def first_between(self, instance_id: int, start: float, end: float) -> dict[str, Any] | None:
        """An instance's first segment in (start, end]."""
        query = {"instance_id": instance_id, "stamp": {"$gt": start, "$lte": end}}
        return next(iter(self._col.find(query, SIGHTING_FIELDS).sort("stamp", 1).limit(1)), None)

    def for_map(self, map_id: str, fields: tuple[str, ...]) -> list[dict[str, Any]]:
        return list(self._col.find({"map_id": map_id}, {f: 1 for f in fields}).sort("_id", 1))

    def count(self, **query: Any) -> int:
        return self._col.count_documents(query)
