"""Counters, stats and the registry: the small aggregates."""

from __future__ import annotations

import pytest


def test_counters_are_sequential(store):
    assert [store.counters.next("class") for _ in range(3)] == [1, 2, 3]
    assert store.counters.next("class", n=5) == 4
    assert store.counters.current("class") == 8
    assert store.counters.next("instance") == 1


def test_stats_histogram(store):
    for value in (0.01, 0.2, 0.2, 3.0, 1000.0):
        store.stats.observe("lat", value)
    rows, count, total = store.stats.histogram("lat")
    buckets = dict(rows)
    assert count == 5 and total == pytest.approx(1003.41)
    assert buckets[0.05] == 1 and buckets[0.25] == 3 and buckets[5.0] == 4
    assert buckets[float("inf")] == 5


def test_registry(store):
    store.registry.touch_robot("r2")
    store.registry.touch_robot("r1")
    store.registry.touch_robot("r1")
    store.maps.touch("m")
    assert store.registry.robot_ids() == ["r1", "r2"] and store.maps.ids() == ["m"]
