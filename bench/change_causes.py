"""Why the service's change answers miss or invent a change, from the labelled segments: the
benchmark's ``--json`` report carries these counts beside the change scores, so that a change
rule is judged by what it fixes, not by one figure.

A true change (session k-1 to k, an object) is *observable* when the simulator's truth
says the camera saw the object (``visible``: at least the benchmark's pixels, within range)
where the change found it: for a disappearance or a move, in a session up to k-1 during
which it stood where it stood in k-1; for an appearance or a move, in session k. What the
patrol never looked at no method can report, so recall is also given over these.

A true change is *missed* when no change of that object was reported for k; its cause,
first that holds:

- ``not in sight before`` / ``not in sight after``: not observable on that side;
- ``not seen before`` (disappeared, moved): in sight, but no segment of it at that place
  (in any session before k), so the graph had nothing to lose;
- ``not seen after`` (appeared, moved): in sight in k, but no segment of it in k;
- ``old instance seen in k``: an instance that held it at that place before k also holds
  a segment of session k (of another object, or of it at its new place): it never went;
- ``joined an older instance`` (appeared, moved): its segments of session k went to an
  instance seen before k, so nothing was new;
- ``test said no``: none of these; the change rule's own tests (place seen empty, ...) did
  not pass.

A reported change is *false* when the object it names (its instance's majority) did not
change in k; its cause: ``no object`` (the instance holds no labelled segment: a piece of
furniture, two objects in one segment; with its count of segments), ``split``
(the object was seen where it stayed under another instance, in k for a disappearance or a
move, in k-1 for an appearance: one object, two instances), or ``not seen in k`` / ``not
seen before`` (it was there, unseen, and the rule read the place as empty / as new).

A reported change of an object that did change, but of another kind, is *of the wrong
kind* (it counts for "object changed", not for the same kind): ``"moved as
disappeared"`` and the like, with why, for a move reported as a disappearance or an
appearance: ``not seen after`` / ``not seen before`` (no segment of it at the other
place), ``joined an older instance`` (its segments of session k went to an instance
seen before k), ``old instance seen in k``, ``also appeared`` / ``also disappeared``
(the other side was reported on its own), or ``unpaired`` (none of these)."""

from __future__ import annotations

from collections import Counter, defaultdict
from collections.abc import Callable, Iterable
from datetime import datetime
from typing import Any, Protocol

from models.world import SegmentPublic


class Labelled(Protocol):
    segment: SegmentPublic
    object_id: int | None


def sightings_by_session(
    labelled: Iterable[Labelled], session_of: Callable[[datetime], int]
) -> tuple[dict[int, dict[int, set[int]]], dict[int, set[int]]]:
    """({session: {object: its instances}}, {instance: sessions it holds a segment in}),
    over every segment with an instance (``session_of(stamp)`` gives a stamp's session)."""
    objects: dict[int, dict[int, set[int]]] = defaultdict(lambda: defaultdict(set))
    sessions: dict[int, set[int]] = defaultdict(set)
    for s in labelled:
        iid = s.segment.instance_id
        if iid is None:
            continue
        k = session_of(s.segment.stamp)
        sessions[iid].add(k)
        if s.object_id is not None:
            objects[k][s.object_id].add(iid)
    return objects, sessions


def in_sight(
    k: int,
    kind: str,
    oid: int,
    visible: dict[int, set[int]],
    placements: list[dict[int, Any]],
) -> tuple[bool, bool]:
    """(seen where it was before the change, seen where it is after; True where the
    change has no such side), by the simulator's truth (module docstring)."""
    before = kind == "appeared" or any(
        oid in visible.get(j, set()) and placements[j].get(oid) == placements[k - 1].get(oid)
        for j in range(k)
    )
    after = kind == "disappeared" or oid in visible.get(k, set())
    return before, after


def change_causes(
    predicted: list[tuple[int, str, int | None, int | None]],
    actual: list[tuple[int, str, int]],
    labelled: Iterable[Labelled],
    session_of: Callable[[datetime], int],
    visible: dict[int, set[int]],
    placements: list[dict[int, Any]],
) -> dict[str, Any]:
    """{"missed": {cause: count}, "false": {cause: count}, "wrong_kind": {"<true kind> as
    <reported kind>[: why]": count}, "observable": n, "observable
    found": m} for changes as (session, kind, object), ``predicted`` naming the majority
    object of the reported instance and that instance; ``visible``: {session: objects in sight},
    ``placements``: each session's {object: placement}."""
    labelled = list(labelled)
    seen, held = sightings_by_session(labelled, session_of)
    reported = {(k, oid) for k, _, oid, _ in predicted}
    true_pairs = {(k, oid) for k, _, oid in actual}
    missed: Counter[str] = Counter()
    observable = found = 0
    for k, kind, oid in actual:
        sight_before, sight_after = in_sight(k, kind, oid, visible, placements)
        if sight_before and sight_after:
            observable += 1
            found += (k, oid) in reported
        if (k, oid) in reported:
            continue
        place = placements[k - 1].get(oid)
        before = set().union(*(seen[j].get(oid, set()) for j in range(k)
                               if placements[j].get(oid) == place))  # fmt: skip
        after = seen[k].get(oid, set())
        if not sight_before:
            cause = "not in sight before"
        elif not sight_after:
            cause = "not in sight after"
        elif kind != "appeared" and not before:
            cause = "not seen before"
        elif kind != "disappeared" and not after:
            cause = "not seen after"
        elif kind != "appeared" and any(k in held[i] for i in before):
            cause = "old instance seen in k"
        elif kind != "disappeared" and any(min(held[i]) < k for i in after):
            cause = "joined an older instance"
        else:
            cause = "test said no"
        missed[f"{kind}: {cause}"] += 1
    false: Counter[str] = Counter()
    wrong_kind: Counter[str] = Counter()
    true_kind = {(k, oid): kind for k, kind, oid in actual}
    appeared = {(k, oid) for k, kind, oid, _ in predicted if kind == "appeared"}
    gone = {(k, oid) for k, kind, oid, _ in predicted if kind == "disappeared"}
    segments = Counter(s.segment.instance_id for s in labelled)
    for k, kind, named, iid in predicted:
        if named is not None and (k, named) in true_pairs:
            truth = true_kind[(k, named)]
            if truth != kind:
                why = ""
                if truth == "moved" and kind == "disappeared":
                    why = _unpaired_why(k, named, seen[k].get(named, set()), held, appeared)
                elif truth == "moved" and kind == "appeared":
                    old = seen[k - 1].get(named, set()) - {iid}
                    if (k, named) in gone:
                        why = ": also disappeared"
                    elif any(k in held[i] for i in old):
                        why = ": old instance seen in k"
                    else:
                        why = ": not seen before" if not old else ": unpaired"
                wrong_kind[f"{truth} as {kind}{why}"] += 1
            continue
        other = k - 1 if kind == "appeared" else k  # where the object was, unchanged
        if named is None:
            cause = "no object, 1 segment" if segments[iid] <= 1 else "no object, 2+ segments"
        elif seen[other].get(named):
            cause = "split"
        else:
            cause = "not seen before" if kind == "appeared" else "not seen in k"
        false[f"{kind}: {cause}"] += 1
    return {
        "missed": dict(sorted(missed.items())),
        "false": dict(sorted(false.items())),
        "wrong_kind": dict(sorted(wrong_kind.items())),
        "observable": observable,
        "observable_found": found,
    }


def _unpaired_why(
    k: int,
    oid: int,
    after: set[int],
    held: dict[int, set[int]],
    appeared: set[tuple[int, int | None]],
) -> str:
    """Why a moved object read as a disappearance: what became of it at its new place."""
    if not after:
        return ": not seen after"
    if all(min(held[i]) < k for i in after):
        return ": joined an older instance"
    if (k, oid) in appeared:
        return ": also appeared"
    return ": unpaired"
