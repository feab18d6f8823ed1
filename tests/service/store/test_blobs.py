"""Blobs: small ones inline, large ones in GridFS."""

from __future__ import annotations

import pymongo
import pytest

from service.errors import NotFound
from service.store import blobs as blobs_module


def test_blobs_inline_and_gridfs(store, db, monkeypatch):
    small = bytes(range(256)) * 10
    blob = store.blobs.put(small, content_type="image/png")
    assert blob.startswith("b_") and store.blobs.get(blob) == small
    store.blobs.delete(blob)
    missing_ids = [blob]
    if isinstance(db, pymongo.database.Database):  # GridFS needs a real client, not mongomock
        monkeypatch.setattr(blobs_module, "INLINE_MAX_BYTES", 100)
        big = b"\x00\xff" * 5000
        gblob = store.blobs.put(big, content_type="application/octet-stream")
        assert gblob.startswith("g_") and store.blobs.get(gblob) == big
        store.blobs.delete(gblob)
        missing_ids += [gblob, "g_notanid"]
    for missing in missing_ids:
        with pytest.raises(NotFound):
            store.blobs.get(missing)
