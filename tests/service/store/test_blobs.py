"""Blobs: small ones inline, large ones in GridFS."""

from __future__ import annotations

import pymongo
import pytest

from migrations.runner import apply_all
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


def test_blob_files_are_read_by_any_store_with_the_dir_and_usage_counts_them(db, tmp_path):
    from service.store import Store

    apply_all(db)
    files = Store(db, blob_dir=tmp_path / "blobs")
    data = b"\x89PNG" + bytes(range(256)) * 40
    blob = files.blobs.put(data, content_type="image/png")
    assert blob.startswith("f_") and files.blobs.get(blob) == data
    (path,) = (tmp_path / "blobs").glob("*/f_*")
    assert path.read_bytes() == data and not list((tmp_path / "blobs").glob("*/*.partial"))
    assert files.blobs.files_usage() == {"documents": 1, "bytes": len(data)}
    inline = Store(db).blobs.put(b"abc", content_type="text/plain")  # no dir: a document
    assert inline.startswith("b_") and files.blobs.get(inline) == b"abc"
    with pytest.raises(NotFound, match="OBJECTWORLD_BLOB_DIR"):
        Store(db).blobs.get(blob)  # a file blob needs the dir
    for bad in ("f_../../etc/passwd", "f_zz"):  # an id never names another path
        with pytest.raises(NotFound):
            files.blobs.get(bad)
    files.blobs.delete_many([blob, inline, "f_0123456789abcdef"])
    with pytest.raises(NotFound):
        files.blobs.get(blob)
    assert files.blobs.files_usage() == {"documents": 0, "bytes": 0}
    if isinstance(db, pymongo.database.Database):  # collStats: not on mongomock
        assert files.usage()["blob files"]["bytes"] == 0
