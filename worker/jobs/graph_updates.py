"""Graph updates for one new segment: join or create its instance and class, merging
components it connects (the older id survives; the others become aliases). Runs under the
map's lock."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from models.world import ObjectDoc
from service.store import Store
from service.store.util import Write
from worker.decisions import HEIGHT_VIEWS_KEPT
from worker.graph import survivor


class IdPool:
    """New ids of one kind for the segments of a frame, reserved in one ``$inc`` when the
    first is needed (a frame of n segments needs at most n). Ids left over are skipped,
    never reused: ids are names, not counts."""

    def __init__(self, store: Store, name: str, size: int) -> None:
        self.store, self.name, self.size = store, name, max(size, 1)
        self._free: list[int] = []

    def next(self) -> int:
        if not self._free:
            first = self.store.counters.next(self.name, self.size)
            self._free = list(range(first, first + self.size))
        return self._free.pop(0)


class GraphWrites:
    """The graph writes of a frame's segments, kept and sent at ``flush`` as one bulk per
    collection: on the embedded database a command costs ~0.7 ms whatever it holds (100
    single updates 61-76 ms, one bulk of 100 8-10 ms), and attaching a segment made ~5.
    Documents read or written here are served from memory, as they stand with the pending
    writes: under the map's lock this worker is the graph's only writer. ``direct`` flushes
    and forgets before a write that goes straight to the database (merges)."""

    def __init__(self, store: Store) -> None:
        self.store = store
        self._docs: dict[str, dict[int, ObjectDoc]] = {"instances": {}, "classes": {}}
        self._writes: dict[str, list[Write]] = {"instances": [], "classes": [], "segments": []}

    def _repo(self, kind: str) -> Any:
        return self.store.instances if kind == "instances" else self.store.classes

    def preload(self, kind: str, obj_ids: set[int]) -> list[ObjectDoc]:
        """Read these documents in one query (those not in memory yet); returns them."""
        docs = self._docs[kind]
        read: list[ObjectDoc] = self._repo(kind).many(
            sorted(i for i in obj_ids if i and i not in docs)
        )
        for doc in read:
            docs[doc.id] = doc
        return read

    def resolve(self, kind: str, obj_id: int) -> tuple[int, ObjectDoc] | None:
        docs = self._docs[kind]

        def get(i: int) -> ObjectDoc | None:
            if i not in docs:
                doc = self._repo(kind).get(i)
                if doc is None:
                    return None
                docs[i] = doc
            return docs[i]

        return self._repo(kind).resolve(obj_id, get)  # type: ignore[no-any-return]

    def create(self, kind: str, obj_id: int, sighting: dict[str, Any], **fields: Any) -> None:
        write, doc = self._repo(kind).create_op(obj_id, sighting, **fields)
        self._writes[kind].append(write)
        self._docs[kind][obj_id] = doc

    def record_sighting(
        self, kind: str, doc: ObjectDoc, sighting: dict[str, Any], **fields: Any
    ) -> None:
        write, after = self._repo(kind).sighting_op(doc, sighting, **fields)
        self._writes[kind].append(write)
        self._docs[kind][doc.id] = after

    def set_graph(
        self, segment_id: str, instance_id: int, class_id: int, position: Any,
        position_voxels: int | None = None,
    ) -> None:  # fmt: skip
        self._writes["segments"].append(
            self.store.segments.graph_op(
                segment_id, instance_id, class_id, position, position_voxels
            )
        )

    def set_position(
        self, segment_id: str, position: dict[str, float], voxels: int, instance_id: int,
        class_id: int,
    ) -> None:  # fmt: skip
        """A sighting's position found from more of its object (``voxels``), where it came
        from fewer; the instance's and class's first and last sightings follow it."""
        self._writes["segments"].append(
            self.store.segments.position_op(segment_id, position, voxels)
        )
        for kind, obj_id in (("instances", instance_id), ("classes", class_id)):
            for end in ("first_seen", "last_seen"):
                self._writes[kind].append(
                    Write(
                        {"_id": obj_id, f"{end}.segment_id": segment_id},
                        {"$set": {f"{end}.position": position}},
                    )
                )

    def direct(self) -> None:
        """Before writing to the database directly: send what is pending, forget what
        was read."""
        self.flush()
        for docs in self._docs.values():
            docs.clear()

    def flush(self) -> None:
        self.store.instances.bulk(self._writes["instances"])
        self.store.classes.bulk(self._writes["classes"])
        self.store.segments.bulk(self._writes["segments"])
        for writes in self._writes.values():
            writes.clear()


@dataclass
class Attachment:
    instance_id: int
    class_id: int
    new_instance: bool
    new_class: bool
    merged_instances: list[int] = field(default_factory=list)
    merged_classes: list[int] = field(default_factory=list)
    #: the segments the merged instances held (now of ``instance_id``)
    absorbed_segments: list[str] = field(default_factory=list)


def attach_segment(
    store: Store,
    *,
    map_id: str,
    segment_id: str,
    sighting: dict[str, Any],
    instance_neighbours: set[int],
    class_neighbours: set[int],
    instance_ids: IdPool,
    class_ids: IdPool,
    writes: GraphWrites | None = None,
    height_view: tuple[float, float] | None = None,
    position_voxels: int | None = None,
) -> Attachment:
    """Give a segment its instance and class (Mason 2014 Sec. VI: components of the graph of
    instance edges, and of instance + class edges). With ``writes`` the graph writes wait
    in it for the caller's flush; without, they are made before this returns.
    ``height_view``: the segment's (height, view depth) when its top was seen; the
    instance keeps the newest HEIGHT_VIEWS_KEPT of them (``height_views``), those of
    instances merged into it included, for ``worker.decisions.consensus_height``."""
    own = writes is None
    w = writes or GraphWrites(store)
    instances: dict[int, ObjectDoc] = {}
    for iid in instance_neighbours:
        found = w.resolve("instances", iid)
        if found is not None:
            instances[found[0]] = found[1]
    class_docs: dict[int, ObjectDoc] = {}
    wanted = {d.class_id for d in instances.values() if d.class_id} | class_neighbours
    for cid in wanted:
        found = w.resolve("classes", cid)
        if found is not None:
            class_docs[found[0]] = found[1]

    new_instance = not instances
    if new_instance:
        instance_id, merged_instances = instance_ids.next(), list[int]()
    else:
        instance_id, merged_instances = survivor(instances)
    new_class = not class_docs
    if new_class:
        class_id, merged_classes = class_ids.next(), list[int]()
    else:
        class_id, merged_classes = survivor(class_docs)

    if merged_instances or merged_classes:
        w.direct()
    absorbed: list[str] = []
    if merged_instances:
        store.instances.merge(instance_id, merged_instances)
        absorbed = store.segments.reassign_instances(merged_instances, instance_id)
    if merged_classes:
        store.classes.merge(class_id, merged_classes)
        store.instances.reassign_class(merged_classes, class_id)
        store.segments.reassign_classes(merged_classes, class_id)

    seen = {**sighting, "instance_id": instance_id}
    views = [list(v) for i in sorted(instances) for v in instances[i].height_views or []]
    if height_view is not None:
        views.append([float(height_view[0]), float(height_view[1])])
    views = views[-HEIGHT_VIEWS_KEPT:]
    if new_instance:
        w.create(
            "instances", instance_id, seen, map_id=map_id, class_id=class_id, height_views=views
        )
    else:
        doc = store.instances.get(instance_id) if merged_instances else instances[instance_id]
        assert doc is not None
        if doc.class_id != class_id and not merged_classes:
            w.direct()
            store.segments.set_class_of_instances([instance_id], class_id)
        w.record_sighting("instances", doc, seen, class_id=class_id, height_views=views)
    if new_class:
        w.create("classes", class_id, seen)
    else:
        doc = store.classes.get(class_id) if merged_classes else class_docs[class_id]
        assert doc is not None
        w.record_sighting("classes", doc, seen)
    w.set_graph(segment_id, instance_id, class_id, sighting["position"], position_voxels)
    if own:
        w.flush()
    return Attachment(
        instance_id, class_id, new_instance, new_class, merged_instances, merged_classes,
        absorbed,
    )  # fmt: skip
