"""API keys: stored hashed, revocable."""

from __future__ import annotations

from models.keys import Role


def test_keys_are_hashed_and_revocable(store, db):
    plaintext, doc = store.keys.create(Role.ROBOT, name="r", robot_id="r1")
    raw = db["api_keys"].find_one({"_id": doc.id})
    assert plaintext not in str(raw)
    assert store.keys.lookup(plaintext).role == Role.ROBOT
    assert store.keys.lookup("ow_wrong") is None
    assert store.keys.revoke(doc.id) and not store.keys.revoke(doc.id)
    assert store.keys.lookup(plaintext).revoked_at is not None
    admin = store.keys.ensure("a-long-bootstrap-secret", Role.ADMIN, name="b", key_id="k_b")
    again = store.keys.ensure("a-long-bootstrap-secret", Role.ADMIN, name="b", key_id="k_b")
    assert admin.id == again.id == "k_b" and len(store.keys.list_all()) == 2
