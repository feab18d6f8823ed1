"""Batch results as versions: ``clusterings`` (a clustering of a map's segments, activated
as the live graph or not), ``parameter_sets`` (thresholds chosen by a sweep) and
``artifacts`` (e.g. a visual vocabulary). Integer ids from ``counters``, ordered by ``seq``
(nx-27017 sorts integer ``_id`` as text). Large payloads (a segment -> cluster assignment,
a vocabulary) are blobs, zlib-compressed JSON or ``.npy`` bytes.

Clustering document: ``{_id, seq, map_id, algorithm, params, state, input {from, to,
segments}, metrics, diff, job_id, error, created_at, computed_at, activated_at,
assignment_blob, label_kind ("labels" | "ids"), activated_blob}``. ``label_kind`` "ids"
means the labels are the instance/class ids themselves (a snapshot, or the ids a version
had when it was last active), which activation restores as they were.
"""

from __future__ import annotations

import json
import zlib
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Generic, TypeVar

from pymongo.database import Database

from models.clock import ts, utcnow
from models.clustering import ArtifactDoc, ClusteringDoc, ParameterSetDoc
from service.store.blobs import BlobStore
from service.store.counters import CounterRepository

D = TypeVar("D")

ACTIVE = "active"
INACTIVE = "inactive"
READY = "ready"


@dataclass(frozen=True)
class Assignment:
    """Per segment: its id, instance label and class label (JSON scalars)."""

    segments: list[str]
    instance: list[Any]
    class_labels: list[Any]

    def encode(self) -> bytes:
        body = {"segments": self.segments, "instance": self.instance, "class": self.class_labels}
        return zlib.compress(json.dumps(body, separators=(",", ":")).encode(), 6)

    @classmethod
    def decode(cls, data: bytes) -> Assignment:
        body = json.loads(zlib.decompress(data))
        return cls(body["segments"], body["instance"], body["class"])


class _Versions(Generic[D]):
    """Integer-numbered versions in one collection, read as ``decode``'s models."""

    def __init__(
        self, db: Database[dict[str, Any]], name: str, counter: str,
        decode: Callable[[dict[str, Any]], D],
    ) -> None:  # fmt: skip
        self._col = db[name]
        self._counters = CounterRepository(db)
        self._counter = counter
        self._decode = decode

    def create(self, **fields: Any) -> int:
        obj_id = self._counters.next(self._counter)
        now = ts(utcnow())
        self._col.insert_one({"_id": obj_id, "seq": obj_id, "created_at": now, **fields})
        return obj_id

    def get(self, obj_id: int) -> D | None:
        doc = self._col.find_one({"_id": obj_id})
        return self._decode(doc) if doc is not None else None

    def update(self, obj_id: int, **fields: Any) -> None:
        self._col.update_one({"_id": obj_id}, {"$set": fields})

    def page(self, *, map_id: str | None, limit: int, after: int | None) -> list[D]:
        """Newest first."""
        query: dict[str, Any] = {}
        if map_id is not None:
            query["map_id"] = map_id
        if after is not None:
            query["seq"] = {"$lt": after}
        return [self._decode(d) for d in self._col.find(query).sort("seq", -1).limit(limit)]

    def with_state(self, state: str) -> list[D]:
        return [self._decode(d) for d in self._col.find({"state": state})]


class ClusteringRepository(_Versions[ClusteringDoc]):
    def __init__(self, db: Database[dict[str, Any]]) -> None:
        super().__init__(db, "clusterings", "clustering", ClusteringDoc.from_mongo)
        self._blobs = BlobStore(db)

    def save_assignment(self, clustering_id: int, a: Assignment, *, field: str) -> str:
        blob = self._blobs.put(a.encode(), content_type="application/x-assignment+zlib")
        self.update(clustering_id, **{field: blob})
        return blob

    def assignment(self, doc: ClusteringDoc, field: str = "assignment_blob") -> Assignment:
        """The labels a version stored in ``field`` (``assignment_blob``, ``activated_blob``)."""
        blob = getattr(doc, field)
        if not blob:
            raise KeyError(f"clustering {doc.id} has no {field}")
        return Assignment.decode(self._blobs.get(str(blob)))

    def snapshot_of(self, map_id: str) -> ClusteringDoc | None:
        """The snapshot of a map's incremental graph, taken at its first activation."""
        doc = self._col.find_one({"map_id": map_id, "algorithm": "incremental"})
        return ClusteringDoc.from_mongo(doc) if doc is not None else None

    def mark_active(self, clustering_id: int, map_id: str) -> None:
        """``clustering_id`` is the map's active version; the one before is inactive."""
        now = ts(utcnow())
        for doc in self._col.find({"state": ACTIVE}, {"map_id": 1}):
            if doc.get("map_id") == map_id and doc["_id"] != clustering_id:
                self.update(int(doc["_id"]), state=INACTIVE)
        self.update(clustering_id, state=ACTIVE, activated_at=now)


class ParameterSetRepository(_Versions[ParameterSetDoc]):
    def __init__(self, db: Database[dict[str, Any]]) -> None:
        super().__init__(db, "parameter_sets", "parameter_set", ParameterSetDoc.from_mongo)


class ArtifactRepository(_Versions[ArtifactDoc]):
    """Versioned artifacts of batch jobs (``kind`` "vocabulary": a visual vocabulary)."""

    def __init__(self, db: Database[dict[str, Any]]) -> None:
        super().__init__(db, "artifacts", "artifact", ArtifactDoc.from_mongo)
        self._blobs = BlobStore(db)

    def put(self, kind: str, data: bytes, **fields: Any) -> int:
        blob = self._blobs.put(data, content_type="application/octet-stream")
        return self.create(kind=kind, blob=blob, size=len(data), **fields)

    def data(self, artifact_id: int) -> bytes:
        doc = self.get(artifact_id)
        if doc is None:
            raise KeyError(artifact_id)
        return self._blobs.get(doc.blob)
