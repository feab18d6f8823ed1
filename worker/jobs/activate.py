"""Activate a clustering version: make it the live instance/class graph, atomically.

1. Claim the activation flag (one activation at a time; the incremental worker stops
   attaching new segments while it is set) and take every map's lock, so no association is
   half-way through.
2. On the first activation of a map, snapshot its incremental graph as a clustering
   version (algorithm ``incremental``), so it can be re-activated (rollback).
3. Map the version's clusters onto the current ids (``stable_ids``; a version that was
   active before gets its own ids back), give segments outside it (other maps, later
   frames, outside its time window) their current ids, and rebuild every instance and
   class document (sightings, first/last seen) from the segments.
4. Write all of that into the inactive graph slot, then flip ``graph_state.slot`` in one
   update (``service.store.graph``): readers switch from the old graph to the new in one
   step.
"""

from __future__ import annotations

import contextlib
import time
from collections import Counter, defaultdict
from typing import Any

from models.clock import ts, utcnow
from models.clustering import ClusteringDoc, ClusteringState
from models.segments import SegmentDoc
from models.world import ObjectDoc
from service.queue.jobs import PermanentJobError
from service.queue.registry import JobContext
from service.store import Store
from service.store.clusterings import Assignment
from service.store.graph import READER_GRACE_S, SLOTS, GraphState, Slot
from service.store.locks import LockTimeout
from worker.clustering.stable_ids import IdMapping, restore_ids, stable_ids
from worker.decisions import HEIGHT_VIEWS_KEPT

ACTIVATION_TTL_S = 900.0
ROW_FIELDS = (
    "stamp", "centroid", "position", "plane_id", "frame_id", "dims", "view_depth_m", "top_hidden"
)
ACTIVATABLE = {ClusteringState.READY.value, ClusteringState.INACTIVE.value}


def _labels(row: SegmentDoc, slot: Slot) -> tuple[int, int]:
    """A graph row's (instance, class) in ``slot`` (``SegmentRepository.graph_rows``)."""
    assert row.slots is not None
    return row.slots[slot.index]


def _height_views(segs: list[SegmentDoc]) -> list[list[float]]:
    """The newest HEIGHT_VIEWS_KEPT (height, view depth) of an instance's segments whose top
    was seen, as the worker keeps them (``worker.jobs.graph_updates.attach_segment``)."""
    seen = sorted((r for r in segs if not r.top_hidden and r.has("dims")),
                  key=lambda r: (r.stamp, r.id))  # fmt: skip
    return [[float(r.dims["height"]), float(r.view_depth_m)]
            for r in seen[-HEIGHT_VIEWS_KEPT:]]  # fmt: skip


def _majority(values: list[int]) -> int:
    counted = Counter(v for v in values if v)
    if not counted:
        return 0
    top = max(counted.values())
    return min(v for v, n in counted.items() if n == top)


def _objects(
    rows: dict[str, SegmentDoc],
    ids: dict[str, int],
    classes: dict[str, int],
    instances: dict[str, int],
    old: list[ObjectDoc],
    aliases: dict[int, int],
    *,
    with_map: bool,
) -> list[ObjectDoc]:
    """The documents of one collection (instances or classes) after activation."""
    now = ts(utcnow())
    members: dict[int, list[SegmentDoc]] = defaultdict(list)
    for sid, oid in ids.items():
        if oid:
            members[oid].append(rows[sid])
    previous = {d.id: d for d in old}
    docs = []
    for oid, segs in members.items():
        first = min(segs, key=lambda r: (r.stamp, r.id))
        last = max(segs, key=lambda r: (r.stamp, r.id))
        doc = ObjectDoc(
            id=oid,
            seq=oid,
            alias_of=0,
            created_at=previous[oid].created_at if oid in previous else now,
            sightings=len(segs),
            first_seen=first.sighting(instances[first.id]),
            last_seen=last.sighting(instances[last.id]),
        )
        if with_map:  # instances carry their map and class, and their views' heights
            doc.map_id = first.map_id
            doc.class_id = _majority([classes[r.id] for r in segs])
            doc.height_views = _height_views(segs)
        docs.append(doc)
    for oid, d in previous.items():
        if oid in members:
            continue
        if oid in aliases:
            d = d.but(alias_of=aliases[oid], merged_at=now)
        docs.append(d)  # an alias stays one; an id with no segments stays as it was
    return docs


def _lock_maps(store: Store, stack: contextlib.ExitStack, maps: list[str], owner: str) -> None:
    for m in sorted(set(maps)):
        stack.enter_context(
            store.locks.hold(f"map:{m}", owner, ttl_s=ACTIVATION_TTL_S, wait_s=ACTIVATION_TTL_S)
        )


def _snapshot(store: Store, map_id: str, rows: list[SegmentDoc], src: Slot) -> int:
    """Record a map's incremental graph as a clustering version (rollback target)."""
    mine = [r for r in rows if r.map_id == map_id and _labels(r, src)[0]]
    now = ts(utcnow())
    sid = store.clusterings.create(
        map_id=map_id,
        algorithm="incremental",
        params={},
        state=ClusteringState.INACTIVE.value,
        input={"segments": len(mine)},
        metrics={
            "segments": len(mine),
            "instances": len({_labels(r, src)[0] for r in mine}),
            "classes": len({_labels(r, src)[1] for r in mine}),
        },
        diff={},
        label_kind="ids",
        computed_at=now,
        activated_at=now,
    )
    a = Assignment(
        [r.id for r in mine],
        [_labels(r, src)[0] for r in mine],
        [_labels(r, src)[1] for r in mine],
    )
    store.clusterings.save_assignment(sid, a, field="assignment_blob")
    return sid


def _mapping(
    labels: list[Any], current: list[int], still: set[int], restore: bool, new_id: Any
) -> IdMapping:
    if restore:
        return restore_ids([int(x) for x in labels], current, still_used=still)
    return stable_ids(labels, current, new_id=new_id, still_used=still)


def _apply(store: Store, doc: ClusteringDoc, state: GraphState, owner: str) -> dict[str, Any]:
    started = time.perf_counter()
    cid, map_id = doc.id, doc.map_id
    src, dst = SLOTS[state.slot], SLOTS[1 - state.slot]
    rows_list = store.segments.graph_rows(ROW_FIELDS)
    rows = {r.id: r for r in rows_list}
    snapshot = None
    if state.clustering_id == 0 and store.clusterings.snapshot_of(map_id) is None:
        snapshot = _snapshot(store, map_id, rows_list, src)

    restore = bool(doc.activated_blob) or doc.label_kind == "ids"
    field = "activated_blob" if doc.activated_blob else "assignment_blob"
    a = store.clusterings.assignment(doc, field)
    keep = [k for k, s in enumerate(a.segments) if s in rows]
    covered = [a.segments[k] for k in keep]
    covered_set = set(covered)
    cur_i = {s: _labels(r, src)[0] for s, r in rows.items()}
    cur_c = {s: _labels(r, src)[1] for s, r in rows.items()}
    still_i = {v for s, v in cur_i.items() if v and s not in covered_set}
    still_c = {v for s, v in cur_c.items() if v and s not in covered_set}

    imap = _mapping([a.instance[k] for k in keep], [cur_i[s] for s in covered], still_i, restore,
                    lambda: store.counters.next("instance"))  # fmt: skip
    cmap = _mapping([a.class_labels[k] for k in keep], [cur_c[s] for s in covered], still_c,
                    restore, lambda: store.counters.next("class"))  # fmt: skip
    new_i, new_c = dict(cur_i), dict(cur_c)
    for k, s in zip(keep, covered, strict=True):
        new_i[s] = imap.ids[int(a.instance[k]) if restore else a.instance[k]]
        new_c[s] = cmap.ids[int(a.class_labels[k]) if restore else a.class_labels[k]]

    src_instances = store.at_slot(src.index).instances.all_docs()
    src_classes = store.at_slot(src.index).classes.all_docs()
    instance_docs = _objects(rows, new_i, new_c, new_i, src_instances, imap.aliases, with_map=True)
    class_docs = _objects(rows, new_c, new_c, new_i, src_classes, cmap.aliases, with_map=False)

    changed = [
        (s, new_i[s], new_c[s])
        for s, r in rows.items()
        if _labels(r, dst) != (new_i[s], new_c[s])
    ]
    written = store.segments.write_slot(dst, changed)
    store.at_slot(dst.index).instances.replace_all(instance_docs)
    store.at_slot(dst.index).classes.replace_all(class_docs)
    if not store.graph.flip(owner, dst.index, cid):
        raise LockTimeout("the activation flag was taken over before the flip")
    store.clusterings.mark_active(cid, map_id)
    ids = Assignment(covered, [new_i[s] for s in covered], [new_c[s] for s in covered])
    store.clusterings.save_assignment(cid, ids, field="activated_blob")
    return {
        "clustering_id": cid,
        "slot": dst.index,
        "snapshot_clustering_id": snapshot,
        "segments": len(covered),
        "segments_written": written,
        "instances": imap.diff["counts"],
        "classes": cmap.diff["counts"],
        "instance_aliases": len(imap.aliases),
        "class_aliases": len(cmap.aliases),
        "seconds": round(time.perf_counter() - started, 2),
    }


def activate(store: Store, clustering_id: int, *, owner: str) -> dict[str, Any]:
    """Make clustering ``clustering_id`` the live graph (see the module docstring)."""
    doc = store.clusterings.get(clustering_id)
    if doc is None:
        raise PermanentJobError(f"clustering {clustering_id} not found")
    state = store.graph.active()
    if doc.state == ClusteringState.ACTIVE and state.clustering_id == clustering_id:
        return {"clustering_id": clustering_id, "skipped": "already active"}
    if doc.state not in ACTIVATABLE | {ClusteringState.ACTIVE.value}:
        raise PermanentJobError(
            f"clustering {clustering_id} is {doc.state.value}, not ready to activate"
        )
    if not store.graph.begin_activation(owner, ACTIVATION_TTL_S):
        raise LockTimeout("another clustering activation is running")
    flipped = False
    try:
        state = store.graph.active()
        wait = state.flipped_at + READER_GRACE_S - time.time()
        if wait > 0:  # readers of the slot about to be rewritten finish first
            time.sleep(wait)
        with contextlib.ExitStack() as stack:
            _lock_maps(store, stack, [*store.maps.ids(), doc.map_id], owner)
            result = _apply(store, doc, state, owner)
            flipped = True
        return result
    finally:
        if not flipped:
            store.graph.end_activation(owner)


def run(ctx: JobContext, params: dict[str, Any]) -> dict[str, Any]:
    """Job ``activate``: ``{clustering_id}``."""
    ctx.progress(0.1, "activating")
    result = activate(
        ctx.store, int(params["clustering_id"]), owner=f"{ctx.job.id}:{ctx.job.attempts}"
    )
    ctx.progress(1.0, "done")
    return result
