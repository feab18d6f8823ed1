"""Which copy of the instance/class graph readers see (``graph_state``).

The graph is stored twice, in two *slots*: slot 0 is the segments' ``instance_id`` /
``class_id`` with the ``instances`` / ``classes`` collections, slot 1 the ``*_1`` fields
and collections. Readers and the incremental worker use the active slot. Activating a
batch clustering writes the other slot while nobody looks at it, then flips
``graph_state.slot`` in one single-document update: a reader sees the old graph or the new
one, never a mix (issue 5). The next activation may only start writing the now-inactive
slot a grace period after the flip, so a request that read the slot just before it can
finish on the copy it started with.

While an activation runs, ``activating_until`` is in the future and the incremental worker
waits before attaching segments (it holds no lock while it waits).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

from pymongo import ReturnDocument
from pymongo.database import Database
from pymongo.errors import DuplicateKeyError

from models.clock import ts, utcnow

STATE_ID = "graph"
#: Least time between a flip and the next write of the slot it left.
READER_GRACE_S = 5.0


@dataclass(frozen=True)
class Slot:
    index: int
    instance_field: str
    class_field: str
    instances: str
    classes: str


SLOTS = (
    Slot(0, "instance_id", "class_id", "instances", "classes"),
    Slot(1, "instance_id_1", "class_id_1", "instances_1", "classes_1"),
)


@dataclass(frozen=True)
class GraphState:
    slot: int
    clustering_id: int  # 0: the incremental graph, never batch-reclustered
    flipped_at: float
    activating_owner: str
    activating_until: float

    @property
    def activating(self) -> bool:
        return bool(self.activating_owner) and self.activating_until > time.time()


class GraphStateRepository:
    def __init__(self, db: Database[dict[str, Any]]) -> None:
        self._col = db["graph_state"]

    def _ensure(self) -> None:
        try:
            self._col.insert_one(
                {
                    "_id": STATE_ID,
                    "slot": 0,
                    "clustering_id": 0,
                    "flipped_at": 0.0,
                    "activating_owner": "",
                    "activating_until": 0.0,
                }
            )
        except DuplicateKeyError:
            pass

    def active(self) -> GraphState:
        doc = self._col.find_one({"_id": STATE_ID})
        if doc is None:
            return GraphState(0, 0, 0.0, "", 0.0)
        return GraphState(
            int(doc.get("slot", 0)),
            int(doc.get("clustering_id", 0)),
            float(doc.get("flipped_at", 0.0)),
            str(doc.get("activating_owner") or ""),
            float(doc.get("activating_until", 0.0)),
        )

    def begin_activation(self, owner: str, ttl_s: float) -> bool:
        """Claim the right to activate (one activation at a time); False if another runs."""
        self._ensure()
        now = time.time()
        doc = self._col.find_one_and_update(
            {"_id": STATE_ID, "activating_until": {"$lt": now}},
            {"$set": {"activating_owner": owner, "activating_until": now + ttl_s}},
            return_document=ReturnDocument.AFTER,
        )
        if doc is not None:
            return True
        # re-entry by the same owner (a retried job)
        doc = self._col.find_one_and_update(
            {"_id": STATE_ID, "activating_owner": owner},
            {"$set": {"activating_until": now + ttl_s}},
            return_document=ReturnDocument.AFTER,
        )
        return doc is not None

    def extend_activation(self, owner: str, ttl_s: float) -> bool:
        result = self._col.update_one(
            {"_id": STATE_ID, "activating_owner": owner},
            {"$set": {"activating_until": time.time() + ttl_s}},
        )
        return result.matched_count == 1

    def flip(self, owner: str, slot: int, clustering_id: int) -> bool:
        """Make ``slot`` the one readers see and end the activation, in one update."""
        result = self._col.update_one(
            {"_id": STATE_ID, "activating_owner": owner},
            {
                "$set": {
                    "slot": slot,
                    "clustering_id": clustering_id,
                    "flipped_at": ts(utcnow()),
                    "activating_owner": "",
                    "activating_until": 0.0,
                }
            },
        )
        return result.matched_count == 1

    def end_activation(self, owner: str) -> None:
        self._col.update_one(
            {"_id": STATE_ID, "activating_owner": owner},
            {"$set": {"activating_owner": "", "activating_until": 0.0}},
        )
