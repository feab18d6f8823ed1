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
