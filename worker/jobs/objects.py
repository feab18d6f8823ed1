"""Graph updates for one new segment: join or create its instance and class, merging
components it connects (the older id survives; the others become aliases). Runs under the
map's lock."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from service.store import Store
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


@dataclass
class Attachment:
    instance_id: int
    class_id: int
    new_instance: bool
    new_class: bool
    merged_instances: list[int] = field(default_factory=list)
    merged_classes: list[int] = field(default_factory=list)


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
) -> Attachment:
    """Give a segment its instance and class (Mason 2014 Sec. VI: components of the graph of
    instance edges, and of instance + class edges)."""
    instances: dict[int, dict[str, Any]] = {}
    for iid in instance_neighbours:
        found = store.instances.resolve(iid)
        if found is not None:
            instances[found[0]] = found[1]
    class_docs: dict[int, dict[str, Any]] = {}
    wanted = {d["class_id"] for d in instances.values() if d.get("class_id")} | class_neighbours
    for cid in wanted:
        found = store.classes.resolve(cid)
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

    if merged_instances:
        store.instances.merge(instance_id, merged_instances)
        store.segments.reassign_instances(merged_instances, instance_id)
    if merged_classes:
        store.classes.merge(class_id, merged_classes)
        store.instances.reassign_class(merged_classes, class_id)
        store.segments.reassign_classes(merged_classes, class_id)

    seen = {**sighting, "instance_id": instance_id}
    if new_instance:
        store.instances.create(instance_id, seen, map_id=map_id, class_id=class_id)
    else:
        doc = store.instances.get(instance_id) if merged_instances else instances[instance_id]
        assert doc is not None
        if doc.get("class_id") != class_id and not merged_classes:
            store.segments.set_class_of_instances([instance_id], class_id)
        store.instances.record_sighting(doc, seen, class_id=class_id)
    if new_class:
        store.classes.create(class_id, seen)
    else:
        doc = store.classes.get(class_id) if merged_classes else class_docs[class_id]
        assert doc is not None
        store.classes.record_sighting(doc, seen)
    store.segments.set_graph(segment_id, instance_id, class_id, sighting["position"])
    return Attachment(
        instance_id, class_id, new_instance, new_class, merged_instances, merged_classes
    )
