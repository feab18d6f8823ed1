"""What the store relies on, checked on every backend; and the nx-27017 0.8.1 defects the
store works around (datetimes and sub-documents written by update operators)."""

from __future__ import annotations

import threading
from datetime import UTC, datetime

import pytest
from pymongo import ReturnDocument
from pymongo.errors import DuplicateKeyError


def test_update_operators_we_use(db):
    col = db["compat"]
    col.insert_one({"_id": "a", "tags": [1]})
    col.update_one({"_id": "a"}, {"$set": {"t": 1.5, "sub": {"x": 1.0}}, "$inc": {"n": 2}})
    col.update_one({"_id": "a"}, {"$addToSet": {"tags": {"$each": [1, 2, 3]}}})
    col.update_one({"_id": "a"}, {"$max": {"t": 2.5}, "$min": {"lo": 0.5}})
    col.update_one({"_id": "a"}, {"$set": {"sub.y": 2.0}, "$unset": {"n": ""}})
    doc = col.find_one({"_id": "a"})
    assert doc == {"_id": "a", "tags": [1, 2, 3], "t": 2.5, "lo": 0.5, "sub": {"x": 1.0, "y": 2.0}}


def test_float_times_compare_and_sort(db):
    col = db["compat"]
    col.insert_many([{"_id": i, "at": 1000.0 + i} for i in range(10)])
    col.update_one({"_id": 3}, {"$set": {"at": 2000.0}})
    assert [d["_id"] for d in col.find({"at": {"$lt": 1005.0}}).sort("at", -1)] == [4, 2, 1, 0]


def test_atomic_claim_with_sort(db):
    col = db["compat"]
    col.insert_many(
        [
            {"_id": f"j{i}", "state": "queued", "priority": i % 2, "created_at": float(i)}
            for i in range(6)
        ]
    )
    order = []
    while doc := col.find_one_and_update(
        {"state": "queued", "created_at": {"$lte": 100.0}},
        {"$set": {"state": "running"}, "$inc": {"attempts": 1}},
        sort=[("priority", -1), ("created_at", 1)],
        return_document=ReturnDocument.AFTER,
    ):
        assert doc["attempts"] == 1
        order.append(doc["_id"])
    assert order == ["j1", "j3", "j5", "j0", "j2", "j4"]


def test_unique_index_raises_duplicate(db):
    col = db["compat"]
    col.create_index("k", unique=True)
    col.insert_one({"k": 1})
    with pytest.raises(DuplicateKeyError):
        col.insert_one({"k": 1})


def test_concurrent_claims_never_duplicate(wire_db):
    col = wire_db["compat"]
    col.insert_many([{"_id": i, "state": "queued"} for i in range(200)])
    claimed: list[int] = []
    lock = threading.Lock()

    def claimer() -> None:
        while doc := col.find_one_and_update(
            {"state": "queued"}, {"$set": {"state": "running"}}, sort=[("_id", 1)]
        ):
            with lock:
                claimed.append(doc["_id"])

    threads = [threading.Thread(target=claimer) for _ in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert sorted(claimed) == list(range(200))


def test_nx_defects_the_store_avoids(wire_db):
    """nx-27017 0.8.1: ``$set`` of a datetime stores a string; ``$push`` of a sub-document
    stores a JSON string. If these start passing, the workarounds can go (see util.py)."""
    col = wire_db["compat"]
    now = datetime.now(UTC)
    col.insert_one({"_id": 1})
    col.update_one({"_id": 1}, {"$set": {"when": now}, "$push": {"log": {"a": 1}}})
    doc = col.find_one({"_id": 1})
    assert isinstance(doc["when"], str)
    assert doc["log"] == ['{"a":1}']


def test_nx_upsert_with_dotted_inc_defect(wire_db):
    """nx-27017 0.8.1: an upsert with a dotted ``$inc`` path makes a literal dotted key;
    StatsRepository creates its document first for that reason."""
    col = wire_db["compat"]
    col.update_one({"_id": "h"}, {"$inc": {"b.k": 1}}, upsert=True)
    assert col.find_one({"_id": "h"}) == {"_id": "h", "b.k": 1}


def test_nx_replace_one_upsert_defect(wire_db):
    """nx-27017 0.8.1: ``replace_one(..., upsert=True)`` on a missing id inserts nothing;
    the store upserts with ``update_one`` + ``$setOnInsert`` instead."""
    col = wire_db["compat"]
    col.replace_one({"_id": "r"}, {"v": 1}, upsert=True)
    assert col.find_one({"_id": "r"}) is None
    col.update_one({"_id": "u"}, {"$setOnInsert": {"v": 1}}, upsert=True)
    assert col.find_one({"_id": "u"}) == {"_id": "u", "v": 1}


def test_nx_sorts_integer_ids_as_text(wire_db):
    """nx-27017 0.8.1 sorts integer ``_id`` values as text while ``$gt`` compares numbers;
    instances and classes are paged by a numeric ``seq`` field instead."""
    col = wire_db["compat"]
    col.insert_many([{"_id": i, "seq": i} for i in (1, 2, 10)])
    assert [d["_id"] for d in col.find().sort("_id", 1)] == [1, 10, 2]
    assert [d["_id"] for d in col.find().sort("seq", 1)] == [1, 2, 10]
