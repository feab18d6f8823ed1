"""Segments (``segments``): per-frame object candidates with their descriptors and their
current instance and class (0 until association has run: not null, see objects.LIVE).
Documents are built by the worker (see worker/jobs/records.py)."""

from __future__ import annotations

from typing import Any

from pymongo import UpdateOne
from pymongo.database import Database

#: Fields instance association reads from candidate segments.
ASSOCIATION_FIELDS = (
    "frame_id",
    "stamp",
    "instance_id",
    "class_id",
    "voxels",
    "hull",
    "dims",
    "view_depth_m",
    "crop_png",
    "pixels_per_metre",
    "vfh",
    "centroid",
    "pixel_count",
)
#: Fields of the public view (everything but descriptors).
PUBLIC_EXCLUDE = {"voxels": 0, "vfh": 0, "crop_png": 0, "orb": 0, "orb_xy": 0, "color_hist": 0}


class SegmentRepository:
    def __init__(self, db: Database[dict[str, Any]]) -> None:
        self._col = db["segments"]

    def upsert_many(self, docs: list[dict[str, Any]]) -> None:
        """Write segments by id; re-running a frame rewrites the same documents, keeping any
        instance/class already assigned."""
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
        return self._col.find_one({"_id": segment_id}, PUBLIC_EXCLUDE if public else None)

    def by_frame(self, frame_id: str, *, public: bool = True) -> list[dict[str, Any]]:
        projection = PUBLIC_EXCLUDE if public else None
        return list(self._col.find({"frame_id": frame_id}, projection).sort("index", 1))

    def many(
        self, ids: list[str], fields: tuple[str, ...] = ASSOCIATION_FIELDS
    ) -> list[dict[str, Any]]:  # noqa: E501
        if not ids:
            return []
        return list(self._col.find({"_id": {"$in": ids}}, {f: 1 for f in fields}))

    def class_candidates(
        self,
        map_id: str,
        dims: tuple[float, float, float],
        ratio: float,
        *,
        exclude_instance: int | None,
        limit: int,
    ) -> list[dict[str, Any]]:
        """Segments whose height, width and depth are each within ``ratio`` of ``dims``
        (an indexed range on height, then width and depth), newest first."""
        h, w, d = dims
        query: dict[str, Any] = {
            "map_id": map_id,
            "dims.height": {"$gte": h * ratio, "$lte": h / ratio},
            "dims.width": {"$gte": w * ratio, "$lte": w / ratio},
            "dims.depth": {"$gte": d * ratio, "$lte": d / ratio},
            "instance_id": {"$gt": 0},
        }
        if exclude_instance is not None:
            query["instance_id"] = {"$gt": 0, "$ne": exclude_instance}
        cursor = self._col.find(query, {f: 1 for f in ASSOCIATION_FIELDS}).sort("stamp", -1)
        return list(cursor.limit(limit))

    def set_graph(self, segment_id: str, instance_id: int, class_id: int) -> None:
        self._col.update_one(
            {"_id": segment_id}, {"$set": {"instance_id": instance_id, "class_id": class_id}}
        )

    def reassign_instances(self, old_ids: list[int], instance_id: int) -> None:
        if old_ids:
            self._col.update_many(
                {"instance_id": {"$in": old_ids}}, {"$set": {"instance_id": instance_id}}
            )

    def reassign_classes(self, old_ids: list[int], class_id: int) -> None:
        if old_ids:
            self._col.update_many({"class_id": {"$in": old_ids}}, {"$set": {"class_id": class_id}})

    def set_class_of_instances(self, instance_ids: list[int], class_id: int) -> None:
        if instance_ids:
            self._col.update_many(
                {"instance_id": {"$in": instance_ids}}, {"$set": {"class_id": class_id}}
            )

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
        projection = {
            "frame_id": 1,
            "stamp": 1,
            "map_id": 1,
            "centroid": 1,
            "plane_id": 1,
            "instance_id": 1,
            "class_id": 1,
        }
        docs = list(
            self._col.find(query, projection).sort([("stamp", 1), ("_id", 1)]).limit(limit + 50)
        )
        if after is not None:
            docs = [d for d in docs if (d["stamp"], d["_id"]) > after]
        return docs[:limit]

    def exemplars(self, field: str, value: int, n: int = 5) -> list[str]:
        """The largest segments of an instance or class."""
        cursor = self._col.find({field: value}, {"_id": 1}).sort("pixel_count", -1).limit(n)
        return [d["_id"] for d in cursor]

    def latest_per_instance(self, map_id: str, *, before: float) -> list[dict[str, Any]]:
        """For every instance of a map, its last segment at or before ``before``."""
        rows = self._col.aggregate(
            [
                {
                    "$match": {
                        "map_id": map_id,
                        "stamp": {"$lte": before},
                        "instance_id": {"$gt": 0},
                    }
                },
                {"$sort": {"stamp": 1}},
                {
                    "$group": {
                        "_id": "$instance_id",
                        "segment_id": {"$last": "$_id"},
                        "stamp": {"$last": "$stamp"},
                        "frame_id": {"$last": "$frame_id"},
                        "centroid": {"$last": "$centroid"},
                        "plane_id": {"$last": "$plane_id"},
                        "class_id": {"$last": "$class_id"},
                    }
                },
            ]
        )
        return sorted(rows, key=lambda r: r["_id"])

    def in_window(
        self, map_id: str, start: float, end: float, fields: tuple[str, ...]
    ) -> list[dict[str, Any]]:
        query = {"map_id": map_id, "stamp": {"$gte": start, "$lte": end}}
        return list(self._col.find(query, {f: 1 for f in fields}))

    def for_map(self, map_id: str, fields: tuple[str, ...]) -> list[dict[str, Any]]:
        return list(self._col.find({"map_id": map_id}, {f: 1 for f in fields}).sort("_id", 1))

    def count(self, **query: Any) -> int:
        return self._col.count_documents(query)
