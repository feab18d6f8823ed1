"""Bytes stored per collection (GridFS is ``fs.files`` + ``fs.chunks``), from the server's
``collStats``: what ``objectworld db usage`` and ``/metrics`` report (issue 23)."""

from __future__ import annotations

from typing import Any

from pymongo.database import Database
from pymongo.errors import OperationFailure


def collection_bytes(db: Database[dict[str, Any]]) -> dict[str, dict[str, int]]:
    """{collection: {"documents", "bytes" (data), "storage_bytes", "index_bytes"}}."""
    out: dict[str, dict[str, int]] = {}
    for name in sorted(db.list_collection_names()):
        try:
            stats = db.command({"collStats": name})
        except OperationFailure:  # e.g. a view
            continue
        out[name] = {
            "documents": int(stats.get("count", 0)),
            "bytes": int(stats.get("size", 0)),
            "storage_bytes": int(stats.get("storageSize", 0)),
            "index_bytes": int(stats.get("totalIndexSize", 0)),
        }
    return out
