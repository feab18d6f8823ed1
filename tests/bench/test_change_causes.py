"""Why a change was missed or invented, on constructed labelled segments: each cause once."""

from __future__ import annotations

from dataclasses import dataclass
from datetime import UTC, datetime

from bench.change_causes import change_causes


@dataclass
class Seg:
    instance_id: int | None
    stamp: datetime


@dataclass
class Labelled:
    segment: Seg
    object_id: int | None


def _at(session: int) -> datetime:
    return datetime(2026, 1, 1, 9 + session, tzinfo=UTC)


def _session_of(stamp: datetime) -> int:
    return stamp.hour - 9


def _seen(session: int, obj: int | None, instance: int) -> Labelled:
    return Labelled(Seg(instance, _at(session)), obj)


def test_each_missed_change_gets_its_first_cause():
    labelled = [
        _seen(0, 1, 10),  # object 1: seen before, its instance seen again in 1 (object 9)
        _seen(1, 9, 10),
        _seen(0, 2, 20),  # object 2: seen before, gone, its instance not seen: test said no
        _seen(1, 4, 40),  # object 4 appeared, but joined instance 40, seen in session 0
        _seen(0, 8, 40),
        _seen(1, 5, 50),  # object 5: appeared into a new instance: test said no
    ]
    actual = [
        (1, "disappeared", 1),
        (1, "disappeared", 2),
        (1, "disappeared", 3),  # never seen
        (1, "appeared", 4),
        (1, "appeared", 5),
        (1, "appeared", 6),  # never seen
        (1, "moved", 7),  # never seen
    ]
    # in sight: everything but object 7 in session 1 (at its new place)
    visible = {0: {1, 2, 3, 7, 8}, 1: {4, 5, 6, 9}}
    placements = [{o: "p" for o in (1, 2, 3, 7, 8)}, {o: "p" for o in (4, 5, 6, 8, 9)}]
    got = change_causes([], actual, labelled, _session_of, visible, placements)
    assert got["missed"] == {
        "appeared: joined an older instance": 1,
        "appeared: not seen after": 1,
        "appeared: test said no": 1,
        "disappeared: not seen before": 1,
        "disappeared: old instance seen in k": 1,
        "disappeared: test said no": 1,
        "moved: not in sight after": 1,
    }
    assert got["false"] == {}
    assert (got["observable"], got["observable_found"]) == (6, 0)


def test_a_reported_change_of_the_object_is_not_missed_and_false_ones_are_explained():
    labelled = [
        _seen(0, 1, 10),
        _seen(1, 1, 11),  # object 1 stayed, seen in 1 under a second instance: split
        _seen(0, 2, 20),  # object 2 stayed, not seen in 1
        _seen(0, 3, 30),  # object 3 stayed, seen in 0 under 30 and in 1 under 31
        _seen(1, 3, 31),
        _seen(1, None, 60),
    ]
    predicted = [
        (1, "moved", 5, 50),  # object 5 did disappear: a lenient hit, not missed
        (1, "disappeared", 1, 10),
        (1, "disappeared", 2, 20),
        (1, "appeared", 3, 31),
        (1, "appeared", None, 60),  # instance 60 holds no labelled segment
        (1, "appeared", 6, 61),  # object 6 was never seen before
    ]
    visible = {0: {1, 2, 3, 5}, 1: {1, 3}}
    placements = [{o: "p" for o in (1, 2, 3, 5)}, {o: "p" for o in (1, 2, 3)}]
    got = change_causes(
        predicted, [(1, "disappeared", 5)], labelled, _session_of, visible, placements
    )
    assert got["missed"] == {}
    assert (got["observable"], got["observable_found"]) == (1, 1)
    assert got["false"] == {
        "appeared: no object, 1 segment": 1,
        "appeared: not seen before": 1,
        "appeared: split": 1,
        "disappeared: not seen in k": 1,
        "disappeared: split": 1,
    }


def test_in_sight_before_means_at_the_place_it_left_from():
    """Seen in session 0 at place a, moved unseen to b in session 1, gone in 2: its
    disappearance from b was never in sight; seen at b in 1, it was."""
    placements = [{1: "a"}, {1: "b"}, {}]
    got = change_causes([], [(2, "disappeared", 1)], [], _session_of, {0: {1}}, placements)
    assert got["missed"] == {"disappeared: not in sight before": 1}
    assert got["observable"] == 0
    got = change_causes([], [(2, "disappeared", 1)], [], _session_of, {1: {1}}, placements)
    assert got["missed"] == {"disappeared: not seen before": 1}
    assert got["observable"] == 1


def test_a_change_of_the_wrong_kind_says_what_became_of_the_object():
    """Object 1 moved: its new instance 11 was reported as an appearance beside the old
    instance's disappearance. Object 2 moved: its segments of session 1 joined instance
    20, seen before. Object 3 moved, unseen at its new place. Object 4 disappeared and was
    reported as a move."""
    labelled = [
        _seen(0, 1, 10),
        _seen(1, 1, 11),
        _seen(0, 2, 20),
        _seen(1, 2, 20),
        _seen(0, 3, 30),
        _seen(0, 4, 40),
    ]
    predicted = [
        (1, "disappeared", 1, 10),
        (1, "appeared", 1, 11),
        (1, "disappeared", 2, 20),
        (1, "disappeared", 3, 30),
        (1, "moved", 4, 40),
    ]
    actual = [(1, "moved", 1), (1, "moved", 2), (1, "moved", 3), (1, "disappeared", 4)]
    visible = {0: {1, 2, 3, 4}, 1: {1, 2, 3}}
    placements = [{o: "a" for o in (1, 2, 3, 4)}, {o: "b" for o in (1, 2, 3)}]
    got = change_causes(predicted, actual, labelled, _session_of, visible, placements)
    assert got["wrong_kind"] == {
        "disappeared as moved": 1,
        "moved as appeared: also disappeared": 1,
        "moved as disappeared: also appeared": 1,
        "moved as disappeared: joined an older instance": 1,
        "moved as disappeared: not seen after": 1,
    }
    assert got["missed"] == {} and got["false"] == {}
