"""Generated worlds: deterministic for the seed, loadable, and holding the confusers asked
for (``sim.generate``)."""

from __future__ import annotations

import tomllib

import pytest

from sim.generate import CONFUSER_KINDS, generate_world, to_toml
from sim.scenario import build_scenario
from sim.world import parse_world


def test_the_same_seed_gives_the_same_toml_and_another_seed_another():
    a, b = to_toml(generate_world(3)), to_toml(generate_world(3))
    assert a == b
    assert to_toml(generate_world(4)) != a


@pytest.mark.parametrize("seed", [1, 2, 3, 4, 5])
def test_a_generated_world_loads_places_its_objects_and_has_every_confuser_kind(seed):
    raw = generate_world(seed)
    world = parse_world(tomllib.loads(to_toml(raw)))  # the text round-trips
    assert world.name == f"generated-{seed}" and world.sessions == 6
    assert len(world.classes) == 16 and sum(c.instances for c in world.classes) == 50
    assert all(1 <= c.instances <= 6 for c in world.classes)
    placed = build_scenario(world).sessions[0]
    assert len(placed) >= 40  # a few may start absent or find no room
    by_name = {c["name"]: c for c in raw["classes"]}
    confusers = [c for c in raw["classes"] if "confuses" in c]
    assert {c["confuser"] for c in confusers} == set(CONFUSER_KINDS)
    for c in confusers:
        source = by_name[c["confuses"]]
        if c["confuser"] == "colour":  # the same colour on another shape
            assert c["shape"] != source["shape"]
            assert c["appearance"]["colors"][0] == source["appearance"]["colors"][0]
        elif c["confuser"] == "shape":  # the same shape and size in other colours
            assert (c["shape"], c["size"]) == (source["shape"], source["size"])
            assert not set(map(tuple, c["appearance"]["colors"])) & set(
                map(tuple, source["appearance"]["colors"])
            )
        elif c["confuser"] == "print":  # the same print, a few centimetres taller or shorter
            assert c["appearance"] == source["appearance"] and c["shape"] == "box"
            assert 0.02 <= abs(c["size"][2] - source["size"][2]) <= 0.05
        else:  # the same shape and colour, 10-20% larger or smaller
            ratio = c["size"][2] / source["size"][2]
            assert c["appearance"] == source["appearance"] and c["shape"] == source["shape"]
            assert 1.09 <= max(ratio, 1 / ratio) <= 1.21


@pytest.mark.parametrize("seed", [100, 101, 102, 103, 104])
def test_only_confusers_made_on_purpose_share_a_shape_and_colour(seed):
    classes = generate_world(seed)["classes"]
    looks = [(c["shape"], tuple(c["appearance"]["colors"][0])) for c in classes
             if c.get("confuser") not in ("print", "size")]  # fmt: skip
    assert len(set(looks)) == len(looks)


def test_too_few_classes_are_refused():
    with pytest.raises(ValueError):
        generate_world(1, classes=1)
    with pytest.raises(ValueError):
        generate_world(1, classes=4, objects=30)  # more than six a class
