"""The disappearance method's moves: a disappeared and an appeared event of one class are
one move, nearest pairs first, at any distance; other classes or no class stay apart."""

from __future__ import annotations

from datetime import UTC, datetime

from models.common import Vec3
from models.world import Change, FeatureEvent
from service.queries import _moves

T = datetime(2026, 12, 22, 9, 0, tzinfo=UTC)


def _pair(kind: str, eid: str, instance: int | None, cls: int | None, x: float):
    event = FeatureEvent.model_validate({
        "_id": eid, "map_id": "m", "kind": kind, "noticed_at": T, "noticed_frame": "f",
        "last_seen": T, "position": Vec3(x=x, y=0.0, z=0.8), "clusters": [1], "segments": [],
        "instance_id": instance,
    })  # fmt: skip
    change = Change(kind=kind, instance_id=instance, class_id=cls, method="disappearance",
                    event_id=eid)  # fmt: skip
    return change, event


def test_a_disappearance_and_an_appearance_of_one_class_are_a_move_nearest_first() -> None:
    rows = [
        _pair("disappeared", "g1", 1, 7, 0.0),
        _pair("appeared", "a-far", 2, 7, 5.0),
        _pair("appeared", "a-near", 3, 7, 1.0),
        _pair("appeared", "a-other", 4, 8, 0.1),  # another class
        _pair("disappeared", "g2", 5, None, 0.0),  # no class: stays a disappearance
        _pair("disappeared", "g3", 6, 9, 0.0),
        _pair("appeared", "a-other-room", 9, 9, 30.0),  # carried to another room
    ]
    found, events = [c for c, _ in rows], [e for _, e in rows]
    got = [(c.kind, c.event_id, c.new_instance_id) for c in _moves(found, events)]
    assert got == [
        ("moved", "g1", 3),
        ("appeared", "a-far", None),
        ("appeared", "a-other", None),
        ("disappeared", "g2", None),
        ("moved", "g3", 9),
    ]
