"""Graph updates for one new segment: join or create its instance and class, merging
components it connects (the older id survives; the others become aliases)."""

from __future__ import annotations

from typing import Any

from service.store import Store
from worker.graph import survivor


def _live_instance(store: Store, instance_id: int) -> tuple[int, int | None] | None:
    found = store.instances.resolve(instance_id)
    if found is None:
        return None
    live, doc = found
    return live, doc.get("class_id")


def _live_class(store: Store, class_id: int) -> int | None:
    found = store.classes.resolve(class_id)
    return found[0] if found else None


def attach_segment(
    store: Store,
    *,
    map_id: str,
    segment_id: str,
    sighting: dict[str, Any],
    instance_neighbours: set[int],
    class_neighbours: set[int],
) -> tuple[int, int, dict[str, list[int]]]:
    """Give a segment its instance and class; returns (instance, class, merges) where
    merges lists the instance and class ids that became aliases."""
    instances: dict[int, int | None] = {}
    for iid in instance_neighbours:
        live = _live_instance(store, iid)
        if live is not None:
            instances[live[0]] = live[1]
    classes = {
        c
        for c in (_live_class(store, c) for c in instances.values() if c is not None)
        if c is not None
    }
    classes |= {c for c in (_live_class(store, c) for c in class_neighbours) if c is not None}

    new_instance = not instances
    instance_id, merged_instances = (
        (store.counters.next("instance"), []) if new_instance else survivor(instances)
    )
    new_class = not classes
    class_id, merged_classes = (
        (store.counters.next("class"), []) if new_class else survivor(classes)
    )

    if merged_instances:
        store.instances.merge(instance_id, merged_instances)
        store.segments.reassign_instances(merged_instances, instance_id)
    if merged_classes:
        store.classes.merge(class_id, merged_classes)
        store.instances.reassign_class(merged_classes, class_id)
        store.segments.reassign_classes(merged_classes, class_id)

    instance_sighting = {**sighting, "instance_id": instance_id}
    if new_instance:
        store.instances.create(instance_id, instance_sighting, map_id=map_id, class_id=class_id)
    else:
        store.instances.set_class([instance_id], class_id)
        store.segments.set_class_of_instances([instance_id], class_id)
        store.instances.add_sighting(instance_id, instance_sighting)
    if new_class:
        store.classes.create(class_id, instance_sighting)
    else:
        store.classes.add_sighting(class_id, instance_sighting)
    store.segments.set_graph(segment_id, instance_id, class_id)
    return instance_id, class_id, {"instances": merged_instances, "classes": merged_classes}
