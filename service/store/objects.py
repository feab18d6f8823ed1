"""Instances and classes: small sequential ids per deployment, never reused; when two merge
the older id survives and the other becomes its alias (Mason 2014 Sec. VI + our id rule).

Documents (``instances``; ``classes`` alike without map_id/class_id; ``instances_1`` and
``classes_1`` hold graph slot 1, see ``service.store.graph``):
``{_id: int, map_id, class_id, alias_of: int (0 = live), created_at, sightings,
first_seen: Sighting, last_seen: Sighting}`` with Sighting ``{stamp, map_id, position {x, y,
z}, plane_id, frame_id, segment_id, instance_id}`` (stamps as float seconds)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from pymongo.database import Database

from models.clock import ts, utcnow
from models.world import ObjectDoc
from service.store.graph import SLOTS, Slot
from service.store.util import Write, apply_all, find_ids, update_matching

MAX_ALIAS_DEPTH = 64
#: ``alias_of`` of a live id. Not null: nx-27017 0.8.1 answers null queries inconsistently
#: (``count_documents({"a": None})`` and ``find`` disagree; ``$ne: None`` matches missing).
LIVE = 0


class _Aggregate:
    """What instances and classes share: creation, sightings, aliases, merges."""

    def __init__(self, db: Database[dict[str, Any]], name: str) -> None:
        self._col = db[name]

    def create(self, obj_id: int, sighting: dict[str, Any], **fields: Any) -> None:
        self.create_op(obj_id, sighting, **fields)[0].apply(self._col)

    def create_op(
        self, obj_id: int, sighting: dict[str, Any], **fields: Any
    ) -> tuple[Write, ObjectDoc]:
        """The write creating the object (a no-op if it exists), and its document."""
        doc = {
            **fields,
            "seq": obj_id,
            "alias_of": LIVE,
            "created_at": ts(utcnow()),
            "sightings": 1,
            "first_seen": sighting,
            "last_seen": sighting,
        }
        made = ObjectDoc.from_mongo({"_id": obj_id, **doc})
        return Write({"_id": obj_id}, {"$setOnInsert": doc}, upsert=True), made

    def bulk(self, writes: list[Write]) -> None:
        """Writes made by ``create_op`` and ``sighting_op``, in order, in one command."""
        apply_all(self._col, writes)

    def get(self, obj_id: int) -> ObjectDoc | None:
        doc = self._col.find_one({"_id": obj_id})
        return ObjectDoc.from_mongo(doc) if doc else None

    def many(self, obj_ids: list[int]) -> list[ObjectDoc]:
        """The documents of these ids (aliases as they are), in one query."""
        return [ObjectDoc.from_mongo(d) for d in find_ids(self._col, obj_ids)]

    def resolve(
        self, obj_id: int, get: Callable[[int], ObjectDoc | None] | None = None
    ) -> tuple[int, ObjectDoc] | None:
        """(live id, its document) for an id or one of its aliases; None if unknown.
        ``get`` reads one document (default: from the database)."""
        get = get or self.get
        for _ in range(MAX_ALIAS_DEPTH):
            doc = get(obj_id)
            if doc is None:
                return None
            if not doc.alias_of:
                return obj_id, doc
            obj_id = doc.alias_of
        return None

    def aliases(self, obj_id: int) -> list[int]:
        return sorted(int(d["_id"]) for d in self._col.find({"alias_of": obj_id}, {"_id": 1}))

    def sighting_op(
        self, doc: ObjectDoc, sighting: dict[str, Any], **fields: Any
    ) -> tuple[Write, ObjectDoc]:
        """The write of one more sighting of the object ``doc`` (as just read), and ``doc``
        as it will be after it: the caller holds the map's lock, so read-modify-write is
        safe and saves two round trips."""
        update: dict[str, Any] = dict(fields)
        if sighting["stamp"] > doc.last_seen["stamp"]:
            update["last_seen"] = sighting
        if sighting["stamp"] < doc.first_seen["stamp"]:
            update["first_seen"] = sighting
        ops: dict[str, Any] = {"$inc": {"sightings": 1}}
        if update:
            ops["$set"] = update
        after = doc.but(**update, sightings=doc.sightings + 1)
        return Write({"_id": doc.id}, ops), after

    def add_sighting(self, obj_id: int, sighting: dict[str, Any], *, count: int = 1) -> None:
        """One more sighting; first/last seen move only when the stamp is earlier/later."""
        self._col.update_one({"_id": obj_id}, {"$inc": {"sightings": count}})
        self._col.update_one(
            {"_id": obj_id, "last_seen.stamp": {"$lt": sighting["stamp"]}},
            {"$set": {"last_seen": sighting}},
        )
        self._col.update_one(
            {"_id": obj_id, "first_seen.stamp": {"$gt": sighting["stamp"]}},
            {"$set": {"first_seen": sighting}},
        )

    def merge(self, survivor: int, others: list[int]) -> None:
        """Fold ``others`` into ``survivor``: sightings add up, first/last seen widen, the
        others (and their own aliases) become aliases of the survivor."""
        if not others:
            return
        docs = list(self._col.find({"_id": {"$in": others}, "alias_of": LIVE}))
        now = ts(utcnow())
        for doc in docs:
            self.add_sighting(survivor, doc["last_seen"], count=int(doc.get("sightings", 0)))
            self.add_sighting(survivor, doc["first_seen"], count=0)
        self._col.update_many(
            {"_id": {"$in": others}}, {"$set": {"alias_of": survivor, "merged_at": now}}
        )
        # their own aliases point at the survivor directly
        update_matching(self._col, "alias_of", others, {"$set": {"alias_of": survivor}})

    def page(self, query: dict[str, Any], *, limit: int, after: int | None) -> list[ObjectDoc]:
        """Live objects in id order. Sorted by ``seq`` (a copy of the id): nx-27017 0.8.1
        sorts integer ``_id`` values as text (1, 10, 100, 11, 2...)."""
        q = {**query, "alias_of": LIVE}
        if after is not None:
            q["seq"] = {"$gt": after}
        return [ObjectDoc.from_mongo(d) for d in self._col.find(q).sort("seq", 1).limit(limit)]

    def count(self, **query: Any) -> int:
        return self._col.count_documents(query)

    def all_docs(self) -> list[ObjectDoc]:
        """Every document, aliases included."""
        return [ObjectDoc.from_mongo(d) for d in self._col.find({})]

    def replace_all(self, docs: list[ObjectDoc], batch: int = 1000) -> None:
        """Rewrite the whole collection (activation of a clustering, on an inactive slot)."""
        self._col.delete_many({})
        for k in range(0, len(docs), batch):
            self._col.insert_many([d.to_mongo() for d in docs[k : k + batch]], ordered=False)


class InstanceRepository(_Aggregate):
    def __init__(self, db: Database[dict[str, Any]], slot: Slot = SLOTS[0]) -> None:
        super().__init__(db, slot.instances)

    def set_class(self, instance_ids: list[int], class_id: int) -> None:
        self._col.update_many({"_id": {"$in": instance_ids}}, {"$set": {"class_id": class_id}})

    def reassign_class(self, old_class_ids: list[int], class_id: int) -> None:
        update_matching(self._col, "class_id", old_class_ids, {"$set": {"class_id": class_id}})

    def live_ids_of_class(self, class_id: int) -> list[int]:
        return sorted(
            int(d["_id"])
            for d in self._col.find({"class_id": class_id, "alias_of": LIVE}, {"_id": 1})
        )

    def live_in_map(self, map_id: str) -> list[ObjectDoc]:
        docs = self._col.find({"map_id": map_id, "alias_of": LIVE}).sort("seq", 1)
        return [ObjectDoc.from_mongo(d) for d in docs]


class ClassRepository(_Aggregate):
    def __init__(self, db: Database[dict[str, Any]], slot: Slot = SLOTS[0]) -> None:
        super().__init__(db, slot.classes)
