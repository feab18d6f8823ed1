"""Applying every migration in order yields the declared indexes; re-running is a no-op."""

from __future__ import annotations

from migrations.runner import (
    applied_ids,
    apply_all,
    declared_index_keys,
    discover,
    index_keys,
    pending,
)


def test_migrations_are_numbered_in_order():
    ids = [m.id for m in discover()]
    assert ids == sorted(ids) and ids[0] == "0001_initial"
    assert all(m.description for m in discover())


def test_apply_all_creates_declared_indexes_and_records(db):
    applied = apply_all(db)
    assert applied == [m.id for m in discover()]
    assert applied_ids(db) == set(applied) and pending(db) == []
    for collection, keys in declared_index_keys(discover()).items():
        assert keys <= index_keys(db, collection), collection
    assert ("hash",) in index_keys(db, "api_keys")


def test_apply_all_is_idempotent(db):
    apply_all(db)
    before = {c: index_keys(db, c) for c in declared_index_keys(discover())}
    assert apply_all(db) == []
    for migration in discover():  # even re-running a migration body changes nothing
        migration.up(db)
    assert {c: index_keys(db, c) for c in before} == before


def test_0007_gives_existing_frames_their_own_ids_unique_per_robot(db):
    import pymongo
    import pytest

    apply_all(db)
    db["frames"].drop_indexes()  # as before 0007: frames stored without client_frame_id
    db["frames"].insert_many([{"_id": "a", "robot_id": "r1"}, {"_id": "b", "robot_id": "r2"},
                              {"_id": "c", "robot_id": "r1", "client_frame_id": "c"}])  # fmt: skip
    (m,) = [m for m in discover() if m.id == "0007_frame_ids_per_robot"]
    m.up(db)
    got = {d["_id"]: d["client_frame_id"] for d in db["frames"].find()}
    assert got == {"a": "a", "b": "b", "c": "c"}
    assert ("robot_id", "client_frame_id") in index_keys(db, "frames")
    db["frames"].insert_one({"_id": "a~r2", "robot_id": "r2", "client_frame_id": "a"})
    with pytest.raises(pymongo.errors.DuplicateKeyError):  # r1's "a" is taken for r1 only
        db["frames"].insert_one({"_id": "a2", "robot_id": "r1", "client_frame_id": "a"})
