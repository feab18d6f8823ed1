"""Binary blobs (images, voxel sets, point clouds). An id says where its blob lives, so a
store reads every kind whatever it writes:

- ``f_``: a file under ``OBJECTWORLD_BLOB_DIR`` (``up`` sets it to ``<data_dir>/blobs``
  with the embedded database, which keeps binaries as base64 JSON text: issue 23);
- ``b_``: a document with a binary field in ``blobs`` (up to ``INLINE_MAX_BYTES``),
  written with an upsert (nx-27017 0.8.1 formats every insert into a debug string);
- ``g_``: GridFS, for larger blobs.

The measurements behind each are in docs/benchmarks.md ("Figures moved out of the code")."""

from __future__ import annotations

import contextlib
import hashlib
import os
import re
from pathlib import Path
from typing import Any

import gridfs
from bson import Binary, ObjectId
from bson.errors import InvalidId
from pymongo.database import Database

from models.clock import new_id, ts, utcnow
from service.errors import NotFound

INLINE_MAX_BYTES = 8 * 1024 * 1024
#: a file blob's id (``new_id("f")``): nothing else may name a path
FILE_ID = re.compile(r"^f_[0-9a-f]{8,64}$")


class BlobStore:
    def __init__(self, db: Database[dict[str, Any]], files_dir: Path | None = None) -> None:
        self._col = db["blobs"]
        self._db = db
        self._fs: gridfs.GridFS | None = None
        self.files_dir = files_dir

    def _path(self, blob_id: str) -> Path:
        if self.files_dir is None:
            raise NotFound(f"blob {blob_id} is a file and this process has no OBJECTWORLD_BLOB_DIR")
        if not FILE_ID.match(blob_id):
            raise NotFound(f"blob {blob_id} not found")
        return self.files_dir / blob_id[2:4] / blob_id

    @property
    def _gridfs(self) -> gridfs.GridFS:
        if self._fs is None:  # GridFS creates indexes on first use; only when needed
            self._fs = gridfs.GridFS(self._db)
        return self._fs

    def put(self, data: bytes, *, content_type: str, sha256: str | None = None) -> str:
        """Store ``data`` (``sha256``: its digest, if the caller has it); returns the blob id."""
        if self.files_dir is not None:
            return self._put_file(data)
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

    def _put_file(self, data: bytes) -> str:
        """Write ``data`` to a new file, whole or not at all (a temporary name, then renamed),
        and on the disk before the id is returned: the frame that names it is written after
        (fsync ~1.5 ms for a 585 KB image here, waiting on the disk, not the CPU)."""
        blob_id = new_id("f")
        path = self._path(blob_id)
        path.parent.mkdir(parents=True, exist_ok=True)
        partial = path.with_name(path.name + ".partial")
        with open(partial, "wb") as out:
            out.write(data)
            out.flush()
            os.fsync(out.fileno())
        os.replace(partial, path)
        return blob_id

    def get(self, blob_id: str) -> bytes:
        """The stored bytes; raises NotFound."""
        if blob_id.startswith("f_"):
            try:
                return self._path(blob_id).read_bytes()
            except FileNotFoundError as exc:
                raise NotFound(f"blob {blob_id} not found") from exc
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
        if blob_id.startswith("f_"):
            with contextlib.suppress(FileNotFoundError, NotFound):
                self._path(blob_id).unlink()
        elif blob_id.startswith("g_"):
            try:
                self._gridfs.delete(ObjectId(blob_id[2:]))
            except InvalidId:
                return
        else:
            self._col.delete_one({"_id": blob_id})

    def delete_many(self, blob_ids: list[str]) -> None:
        """Delete these blobs (unknown ids are no error): the inline ones in one command."""
        inline = [b for b in blob_ids if b and not b.startswith(("g_", "f_"))]
        if inline:
            self._col.delete_many({"_id": {"$in": inline}})
        for blob_id in blob_ids:
            if blob_id.startswith(("g_", "f_")):
                self.delete(blob_id)

    def files_usage(self) -> dict[str, int] | None:
        """{"documents", "bytes"} of the blob files (None: this store writes no files)."""
        if self.files_dir is None:
            return None
        count = size = 0
        for path in self.files_dir.glob("*/f_*"):
            if not path.name.endswith(".partial"):
                count += 1
                size += path.stat().st_size
        return {"documents": count, "bytes": size}

    def count(self) -> int:
        """Number of inline blobs (GridFS files cannot be counted on nx-27017)."""
        return self._col.count_documents({})
