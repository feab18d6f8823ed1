"""Binary blobs (images, voxel sets, point clouds).

Blobs up to ``INLINE_MAX_BYTES`` are single documents with a binary field in ``blobs``;
larger ones go to GridFS. Measured on nx-27017 0.8.1 (4 writer threads, 0.5 + 0.3 MB per
frame): 36 frames/s as binary documents against 28 frames/s through GridFS, and a binary
document is one round trip on read. Ids say where a blob lives (``b_`` or ``g_``).

A new blob is written with an upsert (``$setOnInsert`` on a fresh random id), which is an
insert on every backend: nx-27017 0.8.1 formats the whole insert command into a debug
f-string (``repr`` of the payload) before it looks at the log level, which costs ~10 ms
per 585 KB image; the update path does not (insert 20.9 ms vs upsert 11.9 ms per image).
"""

from __future__ import annotations

import hashlib
from typing import Any

import gridfs
from bson import Binary, ObjectId
from bson.errors import InvalidId
from pymongo.database import Database

from models.clock import new_id, ts, utcnow
from service.errors import NotFound

INLINE_MAX_BYTES = 8 * 1024 * 1024


class BlobStore:
    def __init__(self, db: Database[dict[str, Any]]) -> None:
        self._col = db["blobs"]
        self._db = db
        self._fs: gridfs.GridFS | None = None

    @property
    def _gridfs(self) -> gridfs.GridFS:
        if self._fs is None:  # GridFS creates indexes on first use; only when needed
            self._fs = gridfs.GridFS(self._db)
        return self._fs

    def put(self, data: bytes, *, content_type: str, sha256: str | None = None) -> str:
        """Store ``data`` (``sha256``: its digest, if the caller has it); returns the blob id."""
        if len(data) <= INLINE_MAX_BYTES:
            blob_id = new_id("b")
            fields = {
                "data": Binary(data),
                "size": len(data),
                "sha256": hashlib.sha256(data).hexdigest() if sha256 is None else sha256,
                "content_type": content_type,
                "created_at": ts(utcnow()),
            }
            self._col.update_one({"_id": blob_id}, {"$setOnInsert": fields}, upsert=True)
            return blob_id
        oid = self._gridfs.put(data, content_type=content_type)
        return f"g_{oid}"

    def get(self, blob_id: str) -> bytes:
        """The stored bytes; raises NotFound."""
        if blob_id.startswith("g_"):
            try:
                return bytes(self._gridfs.get(ObjectId(blob_id[2:])).read())
            except (gridfs.errors.NoFile, InvalidId) as exc:
                raise NotFound(f"blob {blob_id} not found") from exc
        doc = self._col.find_one({"_id": blob_id}, {"data": 1})
        if doc is None:
            raise NotFound(f"blob {blob_id} not found")
        return bytes(doc["data"])

    def delete(self, blob_id: str) -> None:
        if blob_id.startswith("g_"):
            try:
                self._gridfs.delete(ObjectId(blob_id[2:]))
            except InvalidId:
                return
        else:
            self._col.delete_one({"_id": blob_id})

    def delete_many(self, blob_ids: list[str]) -> None:
        """Delete these blobs (unknown ids are no error): the inline ones in one command."""
        inline = [b for b in blob_ids if b and not b.startswith("g_")]
        if inline:
            self._col.delete_many({"_id": {"$in": inline}})
        for blob_id in blob_ids:
            if blob_id.startswith("g_"):
                self.delete(blob_id)

    def count(self) -> int:
        """Number of inline blobs (GridFS files cannot be counted on nx-27017)."""
        return self._col.count_documents({})
