"""Segments: per-frame object candidates with their current instance and class (0 until
association has run: not null, see objects.LIVE). Documents are built by the worker (see
worker/jobs/documents.py) and read back as ``models.segments.SegmentDoc``.

The descriptors (voxel set, crop, VFH, ORB, points) live in ``segment_descriptors`` under
the same id: nx-27017 reads a whole stored document even for a projection, so keeping
``segments`` small makes every query on it (candidates, history, last-seen) cheaper.
Measured: fetching 60 candidates with descriptors inline took 30 ms, light 4 ms."""

from __future__ import annotations

from typing import Any

import numpy as np
from bson import Binary
from pymongo import UpdateOne
from pymongo.database import Database

from models.segments import SegmentDoc, unpack_hull, unpack_mask  # noqa: F401 (re-exported)
from service.store.graph import SLOTS, Slot
from service.store.util import Write, apply_all, find_ids, newest_first, update_matching

#: Light fields that choose candidates, before their descriptors are fetched.
SELECTION_FIELDS = (
    "frame_id",
    "stamp",
    "instance_id",
    "class_id",
    "hull",
    "dims",
    "aabb_max",
    "top_z",
    "view_depth_m",
    "pixels_per_metre",
    "flatness",
    "top_hidden",
    "position_voxels",
)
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
    "flatness",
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
    "position": 1,
    "plane_id": 1,
    "instance_id": 1,
    "class_id": 1,
}
#: Fields of the public view (everything but descriptors).
#: Fields stored in ``segment_descriptors``.
DESCRIPTOR_FIELDS = ("voxels", "vfh", "crop", "crop_png", "orb", "orb_xy", "color_hist", "ply")
PUBLIC_EXCLUDE = {"cells": 0}


def pack_mask(rle: dict[str, Any]) -> dict[str, Any]:
    """The stored form of a mask RLE: the run lengths as one binary of little-endian uint32
    instead of a list. nx-27017 decodes, copies and re-encodes every list element of every
    document it reads, whatever the projection; the runs were two thirds of a segment's
    elements (office world: 100 light documents by id in 31 ms with the lists, 18 with the
    runs and the hull as binary, read without projection)."""
    return {"box": list(rle["box"]), "counts": Binary(np.asarray(rle["counts"], "<u4").tobytes())}


def pack_hull(hull: np.ndarray) -> Binary:
    """The stored form of a segment's 2-D hull: (N, 2) little-endian float64 (see
    ``pack_mask`` for why not a list)."""
    return Binary(np.ascontiguousarray(hull, dtype="<f8").tobytes())


#: Every slot's graph fields, 0 (unassigned) on a new segment.
GRAPH_FIELDS = tuple(f for s in SLOTS for f in (s.instance_field, s.class_field))


class SegmentRepository:
    """Segments, seen through one graph slot (see ``service.store.graph``): callers read and
    write ``instance_id`` / ``class_id``, stored under that slot's field names."""

    def __init__(self, db: Database[dict[str, Any]], slot: Slot = SLOTS[0]) -> None:
        self._col = db["segments"]
        self._descriptors = db["segment_descriptors"]
        self.slot = slot
        self._names = {"instance_id": slot.instance_field, "class_id": slot.class_field}

    def _f(self, name: str) -> str:
        return self._names.get(name, name)

    def _proj(self, fields: Any) -> Any:
        if fields is None or self.slot.index == 0:
            return fields
        return {self._f(k): v for k, v in dict(fields).items()}

    def _out(self, doc: dict[str, Any]) -> SegmentDoc:
        """The model of a stored document, its graph fields those of this slot."""
        if self.slot.index != 0:
            for name, stored in self._names.items():
                if stored in doc:
                    doc[name] = doc.pop(stored)
                else:
                    doc.pop(name, None)
        return SegmentDoc.from_mongo(doc)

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
                    "$set": {k: v for k, v in d.items() if k != "_id" and k not in GRAPH_FIELDS},
                    "$setOnInsert": dict.fromkeys(GRAPH_FIELDS, 0),
                },
                upsert=True,
            )
            for d in docs
        ]
        if ops:
            self._col.bulk_write(ops, ordered=True)

    def get(self, segment_id: str, *, public: bool = False) -> SegmentDoc | None:
        """A segment; with its descriptors unless ``public``."""
        doc = self._col.find_one({"_id": segment_id}, PUBLIC_EXCLUDE if public else None)
        if doc is None:
            return None
        if not public:
            doc = {**(self._descriptors.find_one({"_id": segment_id}) or {}), **doc}
        return self._out(doc)

    def descriptor(self, segment_id: str, field: str) -> bytes | None:
        """One descriptor field of a segment, encoded as stored (None if absent)."""
        doc = self._descriptors.find_one({"_id": segment_id}, {field: 1})
        return None if doc is None else doc.get(field)

    def descriptors(self, ids: list[str], fields: tuple[str, ...]) -> dict[str, SegmentDoc]:
        """{segment id: a model holding only its ``fields``} from the descriptor documents,
        for segments whose light fields were already read (the embedded database's cost is
        per document)."""
        return {i: SegmentDoc.from_mongo(d) for i, d in self._descriptor_docs(ids, fields).items()}

    def _descriptor_docs(self, ids: list[str], fields: tuple[str, ...]) -> dict[str, Any]:
        """{segment id: its descriptor document with ``fields``}, in one query."""
        if not ids or not fields:
            return {}
        return {d["_id"]: d for d in find_ids(self._descriptors, ids, dict.fromkeys(fields, 1))}

    def by_frame(self, frame_id: str, *, public: bool = True) -> list[SegmentDoc]:
        projection = PUBLIC_EXCLUDE if public else None
        return [
            self._out(d)
            for d in self._col.find({"frame_id": frame_id}, projection).sort("index", 1)
        ]

    def many(
        self, ids: list[str], fields: tuple[str, ...] = ASSOCIATION_FIELDS
    ) -> list[SegmentDoc]:
        """Segments by id with ``fields`` (descriptor fields joined in when asked for)."""
        if not ids:
            return []
        # the light documents whole: nx-27017 projects by copying each whole document, so
        # a projection made these reads slower there (100 documents: 24 against 18 ms)
        docs = find_ids(self._col, ids)
        heavy = tuple(f for f in fields if f in DESCRIPTOR_FIELDS)
        if heavy and docs:
            extra = self._descriptor_docs([d["_id"] for d in docs], heavy)
            docs = [{**extra.get(d["_id"], {}), **d} for d in docs]
        return [self._out(d) for d in docs]

    def graph_op(
        self,
        segment_id: str,
        instance_id: int,
        class_id: int,
        position: dict[str, float] | None = None,
        position_voxels: int | None = None,
    ) -> Write:
        """The write setting the segment's instance and class in this slot, and (live
        association) the position its sighting gives the object, from how many voxels."""
        update: dict[str, Any] = {
            self.slot.instance_field: instance_id,
            self.slot.class_field: class_id,
        }
        if position is not None:
            update["position"] = position
        if position_voxels is not None:
            update["position_voxels"] = int(position_voxels)
        return Write({"_id": segment_id}, {"$set": update})

    def position_op(self, segment_id: str, position: dict[str, float], voxels: int) -> Write:
        """The write giving the segment's sighting a position found from more of its object
        (``voxels``); made only where its position came from fewer."""
        return Write(
            {"_id": segment_id, "position_voxels": {"$lt": int(voxels)}},
            {"$set": {"position": position, "position_voxels": int(voxels)}},
        )

    def of_instance_in_frame(self, instance_id: int, frame_id: str) -> list[SegmentDoc]:
        """The light documents of an instance's segments in one frame (no descriptors)."""
        return [
            d for d in self.by_frame(frame_id, public=False) if d.instance_id == instance_id
        ]

    def bulk(self, writes: list[Write]) -> None:
        """Writes made by ``graph_op``, in order, in one command."""
        apply_all(self._col, writes)

    # Lookups go value by value (an equality on an indexed field is fast on every backend, a
    # ``$in`` on it scans on nx-27017), updates by id (see ``update_matching``).
    def reassign_instances(self, old_ids: list[int], instance_id: int) -> list[str]:
        """The segments of instances ``old_ids`` now of ``instance_id``; returns their ids."""
        i = self.slot.instance_field
        return update_matching(self._col, i, old_ids, {"$set": {i: instance_id}})

    def reassign_classes(self, old_ids: list[int], class_id: int) -> None:
        c = self.slot.class_field
        update_matching(self._col, c, old_ids, {"$set": {c: class_id}})

    def set_class_of_instances(self, instance_ids: list[int], class_id: int) -> None:
        i, c = self.slot.instance_field, self.slot.class_field
        update_matching(self._col, i, instance_ids, {"$set": {c: class_id}})

    def history(
        self,
        *,
        field: str,
        value: int,
        start: float | None,
        end: float | None,
        limit: int,
        after: tuple[float, str] | None = None,
    ) -> list[SegmentDoc]:
        """Sightings of an instance or class (``field`` instance_id/class_id), time-ordered."""
        query: dict[str, Any] = {self._f(field): value}
        stamp: dict[str, float] = {}
        if start is not None:
            stamp["$gte"] = start
        if end is not None:
            stamp["$lte"] = end
        if after is not None:
            stamp["$gte"] = max(stamp.get("$gte", after[0]), after[0])
        if stamp:
            query["stamp"] = stamp
        docs = [
            self._out(d)
            for d in self._col.find(query, self._proj(SIGHTING_FIELDS))
            .sort([("stamp", 1), ("_id", 1)])
            .limit(limit + 50)
        ]
        if after is not None:
            docs = [d for d in docs if (d.stamp, d.id) > after]
        return docs[:limit]

    def exemplars(self, field: str, value: int, n: int = 5) -> list[str]:
        """The largest segments of an instance or class."""
        cursor = (
            self._col.find({self._f(field): value}, {"_id": 1}).sort("pixel_count", -1).limit(n)
        )
        return [d["_id"] for d in cursor]

    def last_before(self, instance_id: int, before: float) -> SegmentDoc | None:
        """An instance's last segment at or before ``before``."""
        return self._nearest(instance_id, {"$lte": before}, -1)

    def first_at_or_after(self, instance_id: int, after: float) -> SegmentDoc | None:
        """An instance's first segment at or after ``after``."""
        return self._nearest(instance_id, {"$gte": after}, 1)

    def _nearest(self, instance_id: int, stamps: dict[str, float], order: int) -> SegmentDoc | None:
        """An instance's segment within ``stamps``, the first in stamp ``order`` (1, -1)."""
        cursor = (
            self._col.find(
                {self.slot.instance_field: instance_id, "stamp": stamps},
                self._proj(SIGHTING_FIELDS),
            )
            .sort("stamp", order)
            .limit(1)
        )
        doc = next(iter(cursor), None)
        return None if doc is None else self._out(doc)

    def last_before_each(
        self, map_id: str, instance_ids: set[int], before: float, *, batch: int | None = None
    ) -> dict[int, SegmentDoc]:
        """The last segment at or before ``before`` of each of these instances of a map.

        Pages of ``batch`` segments (default: four per instance, 32 to 256) read backwards
        along the stamp index (``newest_first``) find them while it pays: the read goes on
        while a page finds at least ``batch // 8`` missing instances (a segment in a page
        costs about an eighth of one ``last_before`` query on the embedded database); the
        instances not found by then get a query each."""
        found: dict[int, SegmentDoc] = {}
        missing = set(instance_ids)
        batch = batch or min(256, max(32, 4 * len(missing)))
        field = self.slot.instance_field
        pages = newest_first(self._col, {"map_id": map_id}, self._proj(SIGHTING_FIELDS),
                             upper=before, page=batch)  # fmt: skip
        while missing and (page := next(pages, None)) is not None:
            new = 0
            for raw in page:
                iid = raw.get(field)
                if iid in missing:
                    missing.discard(iid)
                    found[iid] = self._out(raw)
                    new += 1
            if new < batch // 8:
                break
        for iid in missing:
            doc = self.last_before(iid, before)
            if doc is not None:
                found[iid] = doc
        return found

    def instances_between(self, map_id: str, start: float, end: float) -> set[int]:
        """The instances of a map with a segment in [start, end): one ``distinct``, a single
        reply (a query for each of 500 instances took 640 ms at 100,000 segments on the
        embedded database, this 28 ms)."""
        query = {"map_id": map_id, "stamp": {"$gte": start, "$lt": end}}
        return {int(v) for v in self._col.distinct(self.slot.instance_field, query) if v}

    def for_map(self, map_id: str, fields: tuple[str, ...]) -> list[SegmentDoc]:
        """The map's segments by id, with ``fields``."""
        cursor = self._col.find({"map_id": map_id}, self._proj(dict.fromkeys(fields, 1)))
        return [self._out(d) for d in cursor.sort("_id", 1)]

    def count(self, **query: Any) -> int:
        return self._col.count_documents({self._f(k): v for k, v in query.items()})

    def any_in_map(self, map_id: str) -> bool:
        """Whether the map has a segment (one index lookup, not a count)."""
        return self._col.find_one({"map_id": map_id}, {"_id": 1}) is not None

    # -- batch reclustering: raw access to both slots -------------------------------------
    def graph_rows(self, fields: tuple[str, ...]) -> list[SegmentDoc]:
        """Every segment of every map with ``fields`` and, in ``slots``, both slots'
        (instance, class) as stored (activation rewrites the inactive slot from these)."""
        projection = dict.fromkeys((*fields, "map_id", *GRAPH_FIELDS), 1)
        rows = []
        for doc in self._col.find({}, projection):
            slots = tuple(
                (int(doc.pop(s.instance_field, 0) or 0), int(doc.pop(s.class_field, 0) or 0))
                for s in SLOTS
            )
            rows.append(SegmentDoc.from_mongo({**doc, "slots": slots}))
        return rows

    def write_slot(self, slot: Slot, rows: list[tuple[str, int, int]], batch: int = 1000) -> int:
        """Set ``slot``'s instance/class of the given segments, by id in bulk."""
        ops = [
            UpdateOne({"_id": sid}, {"$set": {slot.instance_field: i, slot.class_field: c}})
            for sid, i, c in rows
        ]
        for k in range(0, len(ops), batch):
            self._col.bulk_write(ops[k : k + batch], ordered=False)
        return len(ops)
