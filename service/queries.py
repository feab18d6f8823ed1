"""Operator queries over the discovered world: instances, classes, sightings, last-seen,
objects at a time, changes between two times. Builds the public schemas from stored
documents; routes and the CLI call it."""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from datetime import datetime
from itertools import takewhile
from typing import Any

import numpy as np

from models.clock import from_ts, ts
from models.common import Vec3
from models.depth_grid import (
    APPEARED_AROUND_CELLS,
    FrameView,
    in_sight,
    saw_empty,
    saw_empty_views,
)
from models.segments import SegmentDoc
from models.world import (
    Change,
    ClassPublic,
    FeatureEvent,
    InstancePublic,
    LastSeen,
    ObjectAt,
    ObjectDoc,
    Position,
    SegmentPublic,
    Sighting,
)
from service.errors import NotFound
from service.store import Store

#: An instance with the sighting a change test is about.
_Seen = tuple[ObjectDoc, dict[str, Any]]

#: An instance of fewer segments than this whose place a later frame had in sight without
#: segmenting it again is noise to the graph's changes (a piece of furniture, two objects
#: in one segment): a real object in sight is segmented again (Mason 2012 Sec. V asks a
#: feature to be seen k times before it counts; docs/benchmarks.md, "Seventeenth stop").
#: Nor is one segment enough for an appearance when no later frame looked: it pairs into a
#: move only (docs/benchmarks.md, "Twenty-first stop").
MIN_CHANGE_SIGHTINGS = 2
#: frames of the look back tested at once for the places of instances brought back
RETURNED_FRAMES_AT_ONCE = 64
#: up to this many instances seen again are asked one by one for a sighting in the look
#: back, more with one ``distinct`` over its segments (embedded database, 100,000
#: segments: a query each about 3 ms, the distinct over a day of 50,000 segments about 1 s)
RETURNED_ONE_BY_ONE = 100
# A disappeared and a newly seen instance of one class are one move at any distance in
# the map, nearest pairs first: an object is carried between rooms as easily as across a
# table (a 10 m cap split moves between the generated worlds' rooms, 10-13 m apart, into
# a disappearance and an appearance; docs/benchmarks.md, "Twenty-first stop").
#: a newly seen instance's segments looked at for class pairs with a disappeared one (_alike)
MOVE_LOOKS = 5


def _position(p: dict[str, Any]) -> Position:
    return Position(x=p["x"], y=p["y"], z=p["z"])


class WorldQueries:
    """Queries over one graph slot. Take ``current()`` once per request, so every read of
    the request sees the same graph version (see ``service.store.graph``)."""

    def __init__(self, store: Store) -> None:
        self.store = store

    def current(self) -> WorldQueries:
        return WorldQueries(self.store.current())

    # -- helpers ---------------------------------------------------------------------------
    def region(self, map_id: str, p: dict[str, Any]) -> str | None:
        return self.store.maps.region_at(map_id, p["x"], p["y"], p["z"], cached=True)

    def sighting(self, s: dict[str, Any] | None) -> Sighting | None:
        if not s:
            return None
        return Sighting(
            stamp=from_ts(s["stamp"]),
            map_id=s["map_id"],
            position=_position(s["position"]),
            plane_id=s.get("plane_id"),
            region=self.region(s["map_id"], s["position"]),
            frame_id=s["frame_id"],
            segment_id=s["segment_id"],
            instance_id=s.get("instance_id") or None,
        )

    def _segment_sighting(self, doc: SegmentDoc) -> Sighting:
        position = doc.sighting_position()
        return Sighting(
            stamp=from_ts(doc.stamp),
            map_id=doc.map_id,
            position=_position(position),
            plane_id=doc.plane_id,
            region=self.region(doc.map_id, position),
            frame_id=doc.frame_id,
            segment_id=doc.id,
            instance_id=doc.instance_id or None,
        )

    # -- segments --------------------------------------------------------------------------
    def segment_public(self, doc: SegmentDoc) -> SegmentPublic:
        return doc.to_public(self.region(doc.map_id, doc.centroid))

    def segment(self, segment_id: str) -> SegmentPublic:
        doc = self.store.segments.get(segment_id, public=True)
        if doc is None:
            raise NotFound(f"segment {segment_id!r} not found", field="segment_id")
        return self.segment_public(doc)

    def frame_segments(self, frame_id: str) -> list[SegmentPublic]:
        if self.store.frames.get(frame_id) is None:
            raise NotFound(f"frame {frame_id!r} not found", field="frame_id")
        return [self.segment_public(d) for d in self.store.segments.by_frame(frame_id)]

    # -- instances and classes -------------------------------------------------------------
    def _resolve(self, kind: str, obj_id: int) -> tuple[int, ObjectDoc, int | None]:
        repo = self.store.instances if kind == "instance" else self.store.classes
        found = repo.resolve(obj_id)
        if found is None:
            raise NotFound(f"{kind} {obj_id} not found", field=f"{kind}_id")
        live, doc = found
        return live, doc, (obj_id if live != obj_id else None)

    def instance_public(
        self, doc: ObjectDoc, resolved_from: int | None = None
    ) -> InstancePublic:  # noqa: E501
        iid = doc.id
        return InstancePublic(
            instance_id=iid,
            map_id=doc.map_id or "",
            class_id=doc.class_id or None,
            sightings=doc.sightings,
            first_seen=self.sighting(doc.first_seen),
            last_seen=self.sighting(doc.last_seen),
            aliases=self.store.instances.aliases(iid),
            resolved_from=resolved_from,
        )

    def class_public(self, doc: ObjectDoc, resolved_from: int | None = None) -> ClassPublic:
        cid = doc.id
        instances = self.store.instances.live_ids_of_class(cid)
        return ClassPublic(
            class_id=cid,
            instance_ids=instances,
            instance_count=len(instances),
            sightings=doc.sightings,
            exemplar_segment_ids=self.store.segments.exemplars("class_id", cid),
            first_seen=self.sighting(doc.first_seen),
            last_seen=self.sighting(doc.last_seen),
            aliases=self.store.classes.aliases(cid),
            resolved_from=resolved_from,
        )

    def instance(self, instance_id: int) -> InstancePublic:
        _, doc, resolved_from = self._resolve("instance", instance_id)
        return self.instance_public(doc, resolved_from)

    def class_(self, class_id: int) -> ClassPublic:
        _, doc, resolved_from = self._resolve("class", class_id)
        return self.class_public(doc, resolved_from)

    def instances(
        self, *, map_id: str | None, class_id: int | None, limit: int, after: int | None
    ) -> list[InstancePublic]:
        query: dict[str, Any] = {}
        if map_id is not None:
            query["map_id"] = map_id
        if class_id is not None:
            query["class_id"] = self._resolve("class", class_id)[0]
        docs = self.store.instances.page(query, limit=limit, after=after)
        return [self.instance_public(d) for d in docs]

    def classes(self, *, limit: int, after: int | None) -> list[ClassPublic]:
        return [self.class_public(d) for d in self.store.classes.page({}, limit=limit, after=after)]

    def last_seen(self, kind: str, obj_id: int) -> LastSeen:
        live, doc, resolved_from = self._resolve(kind, obj_id)
        s = self.sighting(doc.last_seen)
        if s is None:
            raise NotFound(f"{kind} {obj_id} has no sighting", field=f"{kind}_id")
        class_id = live if kind == "class" else (doc.class_id or None)
        if kind == "instance" and class_id:
            class_id = self._resolve("class", class_id)[0]
        return LastSeen(**s.model_dump(), class_id=class_id, resolved_from=resolved_from)

    def history(
        self,
        kind: str,
        obj_id: int,
        *,
        start: datetime | None,
        end: datetime | None,
        limit: int,
        after: tuple[float, str] | None,
    ) -> tuple[int, list[Sighting]]:
        live, _, _ = self._resolve(kind, obj_id)
        docs = self.store.segments.history(
            field=f"{kind}_id",
            value=live,
            start=ts(start) if start else None,
            end=ts(end) if end else None,
            limit=limit,
            after=after,
        )
        return live, [self._segment_sighting(d) for d in docs]

    # -- map views -------------------------------------------------------------------------
    def objects_at(
        self, map_id: str, at: datetime, bbox: tuple[float, float, float, float] | None
    ) -> list[ObjectAt]:
        """Every instance of the map at its last sighting at or before ``at``."""
        t = ts(at)
        out = []
        docs = [d for d in self.store.instances.live_in_map(map_id)
                if d.first_seen and d.first_seen["stamp"] <= t]  # fmt: skip
        # seen again after t: their last segment at or before t, read in one backward scan
        later = {d.id for d in docs if not d.last_seen or d.last_seen["stamp"] > t}
        before_t = self.store.segments.last_before_each(map_id, later, t) if later else {}
        for doc in docs:
            if doc.id in later:
                seg = before_t.get(doc.id)
                s = self._segment_sighting(seg) if seg else None
            else:
                s = self.sighting(doc.last_seen)
            if s is None:
                continue
            p = s.position
            if bbox and not (bbox[0] <= p.x <= bbox[2] and bbox[1] <= p.y <= bbox[3]):
                continue
            out.append(ObjectAt(instance_id=doc.id, class_id=doc.class_id or None, sighting=s))
        return out

    def changes(
        self, map_id: str, start: datetime, end: datetime, method: str = "fused"
    ) -> list[Change]:
        """Changes in [start, end) found by ``method``: ``graph`` (``graph_changes``),
        ``disappearance`` (the feature map's events, Mason 2012; a disappearance and an
        appearance of one class paired into a move, ``_moves``) or ``fused``: the graph's
        changes, each marked ``confirmed`` where a feature-map event of its kind (a move's
        disappearance) of the same instance, or within FUSE_MATCH_M of its place, agrees.
        Events no graph change explains are not added, and graph changes no event confirms
        are not dropped: on office each made the answer worse (docs/benchmarks.md,
        "Thirteenth stop")."""
        if method == "graph":
            return self.graph_changes(map_id, start, end)
        events = self.store.feature_events.between(map_id, ts(start), ts(end))
        found = [self._event_change(e, ts(start), ts(end)) for e in events]
        if method == "disappearance":
            return _moves(found, events)
        if method != "fused":
            raise ValueError(f"unknown method {method!r}")
        graph = self.graph_changes(map_id, start, end)
        used: set[int] = set()
        fused: list[Change] = []
        for change in graph:
            side = change.after if change.kind == "appeared" else change.before
            if side is not None:
                went = change.kind != "appeared"
                match = next(
                    (k for k, (e, c) in enumerate(zip(events, found, strict=True))
                     if k not in used and (e.kind == "disappeared") == went
                     and _same_place(change.instance_id, side, c, e)),
                    None,
                )  # fmt: skip
                if match is not None:
                    used.add(match)
                    change = change.model_copy(
                        update={"confirmed": True, "event_id": events[match].id}
                    )
            fused.append(change)
        return fused

    def _event_change(self, event: FeatureEvent, t0: float, t1: float) -> Change:
        """A feature-map event as a change: a disappearance with its instance's last
        sighting before the window, an appearance with its last in the window (none when
        its segments overlap no instance)."""
        seen = None
        cid = None
        if event.instance_id is not None:
            at = t0 if event.kind == "disappeared" else t1
            seen = self.sighting(self._stored_sighting(event.instance_id, at))
            doc = self.store.instances.get(event.instance_id)
            cid = (doc.class_id or None) if doc else None
        went = event.kind == "disappeared"
        return Change(kind=event.kind, instance_id=event.instance_id, class_id=cid,
                      before=seen if went else None, after=None if went else seen,
                      method="disappearance", event_id=event.id)  # fmt: skip

    def graph_changes(self, map_id: str, start: datetime, end: datetime) -> list[Change]:
        """Instances that appeared (first seen in [start, end), or seen in it again after
        no sighting in as long a time before it, where a frame saw the place empty in as
        long a time before start), disappeared (seen before start, not in
        [start, end), although a frame in [start, end) saw the place empty, and none did
        between its last sighting and start, looking as far back: it was gone before), and
        moved (a disappeared and a newly seen instance of one class, or of two classes
        whose views looked alike, ``_alike``; nearest pairs first: Mason 2014's instance is
        an object at a place, so a moved object is a new instance, or the old one of the
        place it was brought back to). Instances that were
        ``noise`` (one segment, not segmented again by a later look) are left out. Why each
        test is there, measured: docs/benchmarks.md, "Figures moved out of the code" and
        "Seventeenth stop"."""
        t0, t1 = ts(start), ts(end)
        # the window is [start, end): windows laid end to end share no frame, and a frame
        # stamped at ``start`` is in the window (a session's first frame at its start)
        before_t0, before_t1 = t0 - 1e-6, t1 - 1e-6
        # frames read newest first, as far as a test needs them (each test stops at the
        # first frame that answers it)
        views = _Kept(self.store.frames.views(map_id, t0, before_t1))
        # the frames of as long a time before the window (for the tests below; a longer
        # look back would read every frame since an instance's last sighting)
        earlier = _Kept(self.store.frames.views(map_id, t0 - (t1 - t0), before_t0))
        appeared, disappeared = self._first_seen_and_missed(map_id, t0, t1, views, earlier)

        def seen_empty_since(before: dict[str, Any]) -> bool:
            since = takewhile(lambda v: bool(v["stamp"] > before["stamp"]), earlier)
            return any(saw_empty(v, before["position"]) for v in since)

        # ... unless its place was seen empty already before the window, or it was noise
        disappeared = [
            (doc, before)
            for doc, before in disappeared
            if not seen_empty_since(before) and not noise(doc, before, earlier, before=True)
        ]
        appeared = [(doc, after) for doc, after in appeared if not noise(doc, after, views)]
        match = self._moves(map_id, disappeared, appeared, t0, before_t1)
        changes: list[Change] = []
        for gi, (gone, before) in enumerate(disappeared):
            cid = gone.class_id or None
            if gi in match:
                new, after = appeared[match[gi]]
                changes.append(Change(
                    kind="moved", instance_id=gone.id, class_id=cid,
                    before=self.sighting(before), after=self.sighting(after),
                    new_instance_id=new.id,
                ))  # fmt: skip
            else:
                changes.append(Change(kind="disappeared", instance_id=gone.id,
                                      class_id=cid, before=self.sighting(before)))  # fmt: skip
        # ... and an instance first seen in the window appeared only if its place was seen
        # empty before it, within the window's length before the window (else it was there,
        # unseen: the robot had not looked, or the view was blocked), and it was segmented
        # more than once
        used = {appeared[ni][0].id for ni in match.values()}
        for new, after in appeared:
            if new.id in used or new.sightings < MIN_CHANGE_SIGHTINGS:
                continue  # one segment is a move's new place, not an appearance on its own
            if any(
                saw_empty(v, after["position"], around_cells=APPEARED_AROUND_CELLS) for v in earlier
            ):
                changes.append(Change(kind="appeared", instance_id=new.id,
                                      class_id=new.class_id or None,
                                      after=self.sighting(after)))  # fmt: skip
        return changes

    def _first_seen_and_missed(
        self, map_id: str, t0: float, t1: float, views: _Kept, earlier: _Kept
    ) -> tuple[list[_Seen], list[_Seen]]:
        """The live instances of the map first seen in [t0, t1) (with that sighting) or
        brought back (``_returned``), and those seen before t0 and not in [t0, t1) whose
        place a frame of [t0, t1) (``views``) saw empty (with their last sighting before
        t0)."""
        appeared: list[_Seen] = []
        disappeared: list[_Seen] = []
        again: list[ObjectDoc] = []  # seen in the window and before it
        seen_in_window: set[int] | None = None  # read once, when first needed
        for doc in self.store.instances.live_in_map(map_id):
            first, last = doc.first_seen, doc.last_seen
            if not first or not last:
                continue
            iid = doc.id
            if t0 <= first["stamp"] < t1:
                appeared.append((doc, first))
                continue
            if first["stamp"] >= t1:
                continue
            if t0 <= last["stamp"] < t1:
                again.append(doc)  # seen again in the window
                continue
            if last["stamp"] >= t1:
                if seen_in_window is None:
                    seen_in_window = self.store.segments.instances_between(map_id, t0, t1)
                if iid in seen_in_window:
                    again.append(doc)
                    continue
            before = last if last["stamp"] < t0 else self._stored_sighting(iid, t0 - 1e-6)
            if before and any(saw_empty(v, before["position"]) for v in views):
                disappeared.append((doc, before))
        appeared += self._returned(map_id, again, t0, t1, earlier)
        return appeared, disappeared

    def _returned(
        self, map_id: str, again: list[ObjectDoc], t0: float, t1: float, earlier: _Kept
    ) -> list[_Seen]:
        """Of instances seen in [t0, t1) and before t0, those brought back to where they
        stood (an object whose instance Mason 2014's association takes up again): no
        sighting in as long a time before t0, and a frame of that time (``earlier``) saw
        their place empty all around, as an appearance needs (not seen is not gone: a
        robot that looks at a place less often than the window is long sees everything
        again). With their first sighting in the window."""
        if not again:
            return []
        look_back = t0 - (t1 - t0)
        if len(again) <= RETURNED_ONE_BY_ONE:
            absent = [doc for doc in again
                      if (prev := self.store.segments.last_before(doc.id, t0 - 1e-6)) is None
                      or prev.stamp < look_back]  # fmt: skip
        else:
            recent = self.store.segments.instances_between(map_id, look_back, t0)
            absent = [doc for doc in again if doc.id not in recent]
        if not absent:
            return []
        # an instance is an object at a place (Mason 2014): its latest sighting is the place
        places = np.array([[doc.last_seen["position"][a] for a in "xyz"] for doc in absent])
        frames = list(earlier)
        gone = np.zeros(len(absent), bool)
        for i in range(0, len(frames), RETURNED_FRAMES_AT_ONCE):
            batch = frames[i : i + RETURNED_FRAMES_AT_ONCE]
            verdicts = saw_empty_views(batch, places, around_cells=APPEARED_AROUND_CELLS)
            gone |= verdicts.any(axis=0)
        out: list[_Seen] = []
        for doc, went in zip(absent, gone, strict=True):
            seg = self.store.segments.first_at_or_after(doc.id, t0) if went else None
            if seg is not None and seg.stamp < t1:
                out.append((doc, seg.sighting(doc.id)))
        return out

    def _moves(
        self, map_id: str, disappeared: list[_Seen], appeared: list[_Seen], t0: float,
        t1: float,
    ) -> dict[int, int]:  # fmt: skip
        """{index in ``disappeared``: index in ``appeared``} of the moves: the nearest
        (disappeared, newly seen) pairs first, of one class, then of two classes whose
        segments were compared in [t0, t1] and looked alike (``_alike``)."""
        near = [
            (gi, ni, _dist(before["position"], after["position"]))
            for gi, (_, before) in enumerate(disappeared)
            for ni, (_, after) in enumerate(appeared)
        ]

        def same_class(gi: int, ni: int) -> bool:
            a, b = disappeared[gi][0].class_id, appeared[ni][0].class_id
            return (a or None) == (b or None)

        # only newly seen instances that could pair with another class are looked at
        other = sorted({ni for gi, ni, _ in near if not same_class(gi, ni)})
        alike = self._alike(map_id, [appeared[ni] for ni in other], t0, t1)
        pairs = [
            (not same_class(gi, ni), d, gi, ni)
            for gi, ni, d in near
            if same_class(gi, ni)
            or disappeared[gi][0].id in alike.get(appeared[ni][0].id, set())
        ]
        match: dict[int, int] = {}
        taken: set[int] = set()
        for _, _, gi, ni in sorted(pairs):
            if gi not in match and ni not in taken:
                match[gi] = ni
                taken.add(ni)
        return match

    def _alike(
        self, map_id: str, appeared: list[_Seen], t0: float,
        t1: float,
    ) -> dict[int, set[int]]:  # fmt: skip
        """{newly seen instance: the instances whose segments its first MOVE_LOOKS segments
        in [t0, t1] were scored against as a class pair and passed the map's histogram
        and dimension thresholds}, VFH aside (a shape descriptor of the view, and a moved
        object is seen from elsewhere). Office world (192 frames, one worker): of the 5
        moved objects left unpaired, 4 had a new instance of another class; each had such a
        pair with its old instance (histogram 0.06-0.25, ratio 0.85-0.94, VFH 115-356 against
        F = 121), while none of the other new instances nearest to a disappeared one of the
        same height had any."""
        if not appeared:
            return {}
        settings = self.store.maps.settings(map_id)
        found: dict[int, set[str]] = {}
        for new, _ in appeared:
            iid = new.id
            mine = self.store.segments.history(
                field="instance_id", value=iid, start=t0, end=t1, limit=MOVE_LOOKS
            )
            ids = {d.id for d in mine}
            for frame_id in sorted({d.frame_id for d in mine}):
                for e in self.store.edges.for_frame(frame_id):
                    h, v = e.scores.get("histogram"), e.scores.get("dimension_ratio")
                    if (
                        e.kind == "class"
                        and e.a in ids
                        and h is not None
                        and v is not None
                        and h <= settings.histogram_threshold
                        and v >= settings.dimension_ratio_threshold
                    ):
                        found.setdefault(iid, set()).add(e.b)
        others = {b for bs in found.values() for b in bs}
        owner: dict[str, int] = {
            d.id: d.instance_id
            for d in self.store.segments.many(sorted(others), ("instance_id",))
            if d.instance_id
        }
        return {iid: {owner[b] for b in bs if b in owner} for iid, bs in found.items()}

    def _stored_sighting(self, instance_id: int, before: float) -> dict[str, Any] | None:
        seg = self.store.segments.last_before(instance_id, before)
        if seg is None:
            return None
        return seg.sighting(instance_id)


def noise(
    doc: ObjectDoc, seen: dict[str, Any], frames: Iterable[FrameView], *, before: bool = False
) -> bool:
    """An instance of under MIN_CHANGE_SIGHTINGS segments whose place (its sighting
    ``seen``) one of ``frames`` (newest first) after that sighting had in sight without
    segmenting it again (``models.depth_grid.in_sight``); with ``before``, also one of
    them before it (an object that stood there was in sight then too: for a disappearance,
    whose object was there all along, not for an appearance, whose object came). The
    frames nearest after the sighting are tried first: the robot's next look is the
    likeliest to have it in sight, so a long window costs one read of its frames, not a
    test of each."""
    if doc.sightings >= MIN_CHANGE_SIGHTINGS:
        return False
    if not before:
        frames = takewhile(lambda v: bool(v["stamp"] > seen["stamp"]), frames)
    listed = list(frames)
    since = [v for v in listed if v["stamp"] > seen["stamp"]]
    if any(in_sight(v, seen["position"]) for v in reversed(since)):
        return True
    return any(in_sight(v, seen["position"]) for v in listed if v["stamp"] < seen["stamp"])


class _Kept:
    """An iterable over an iterator's items that reads them only as far as a pass asks and
    keeps what it read for the next pass."""

    def __init__(self, items: Iterator[Any]) -> None:
        self._items = items
        self._read: list[Any] = []

    def __iter__(self) -> Iterator[Any]:
        i = 0
        while True:
            if i == len(self._read):
                item = next(self._items, _END)
                if item is _END:
                    return
                self._read.append(item)
            yield self._read[i]
            i += 1


_END = object()


#: a graph change and a feature-map event this close (event centre to the instance's last
#: sighting) are one change, when neither names an instance the other does not
FUSE_MATCH_M = 0.3


def _moves(found: list[Change], events: list[FeatureEvent]) -> list[Change]:
    """A disappearance and an appearance of one class in the window are one move, nearest
    pairs first, at any distance (as the graph's moves: Mason 2014's instance is an
    object at a place, so a moved object is a new instance)."""
    gone = [k for k, c in enumerate(found) if c.kind == "disappeared" and c.class_id]
    came = [k for k, c in enumerate(found) if c.kind == "appeared" and c.class_id]
    pairs = sorted(
        (_dist(_xyz(events[g].position), _xyz(events[n].position)), g, n)
        for g in gone
        for n in came
        if found[g].class_id == found[n].class_id and found[g].instance_id != found[n].instance_id
    )
    match: dict[int, int] = {}
    taken: set[int] = set()
    for _, g, n in pairs:
        if g not in match and n not in taken:
            match[g] = n
            taken.add(n)
    out = []
    for k, c in enumerate(found):
        if k in taken:
            continue
        if k in match:
            new = found[match[k]]
            c = c.model_copy(update={"kind": "moved", "after": new.after,
                                     "new_instance_id": new.instance_id})  # fmt: skip
        out.append(c)
    return out


def _xyz(v: Vec3) -> dict[str, float]:
    return {"x": v.x, "y": v.y, "z": v.z}


def _same_place(
    instance_id: int | None, side: Sighting, found: Change, event: FeatureEvent
) -> bool:
    if found.instance_id is not None and found.instance_id == instance_id:
        return True
    p = side.position
    q = event.position
    return _dist({"x": p.x, "y": p.y, "z": p.z}, {"x": q.x, "y": q.y, "z": q.z}) <= FUSE_MATCH_M


def _dist(a: dict[str, float], b: dict[str, float]) -> float:
    return float(((a["x"] - b["x"]) ** 2 + (a["y"] - b["y"]) ** 2 + (a["z"] - b["z"]) ** 2) ** 0.5)


