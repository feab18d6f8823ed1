"""Where every object is in every session: initial placement and per-session changes
(move on the surface, move to another surface, disappear, appear), as ground truth.

A ground-truth *instance* follows Mason 2014 Sec. III: one physical object at one place.
An object that moves becomes a new instance of the same class; objects never change class.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from sim.world import ObjectClass, Surface, World

#: Free space kept between objects and between an object and a surface edge.
GAP_M = 0.03
PLACEMENT_TRIES = 200


@dataclass(frozen=True)
class SimObject:
    object_id: int  # physical object, 1-based; the value in instance-id images
    class_index: int
    class_name: str


@dataclass(frozen=True)
class Placement:
    instance_id: int  # ground-truth instance (object x place), 1-based
    surface: str
    x: float
    y: float
    z: float  # surface height
    yaw_deg: float


@dataclass
class Scenario:
    objects: list[SimObject]
    sessions: list[dict[int, Placement]]  # per session: object_id -> placement (absent: none)
    changes: list[dict[str, list[int]]] = field(default_factory=list)  # session k-1 -> k

    def instance_class(self) -> dict[int, int]:
        """Ground-truth instance id -> class index."""
        by_object = {o.object_id: o.class_index for o in self.objects}
        return {p.instance_id: by_object[oid] for s in self.sessions for oid, p in s.items()}


def footprint_radius(cls: ObjectClass) -> float:
    w, d, _ = cls.size
    return 0.5 * math.hypot(w, d)


def _fits(cls: ObjectClass, surface: Surface) -> bool:
    r = footprint_radius(cls)
    return cls.size[2] + 0.02 < surface.clearance and 2 * (r + GAP_M) < min(
        surface.width, surface.depth
    )


def _sample_on(
    rng: np.random.Generator,
    cls: ObjectClass,
    surface: Surface,
    taken: list[tuple[float, float, float]],
) -> tuple[float, float, float] | None:
    """A free (x, y, yaw) on ``surface`` for ``cls``, away from ``taken`` (x, y, radius)."""
    r = footprint_radius(cls)
    half_w, half_d = surface.width / 2 - r - GAP_M, surface.depth / 2 - r - GAP_M
    if half_w <= 0 or half_d <= 0:
        return None
    c, s = math.cos(math.radians(surface.yaw_deg)), math.sin(math.radians(surface.yaw_deg))
    for _ in range(PLACEMENT_TRIES):
        u, v = rng.uniform(-half_w, half_w), rng.uniform(-half_d, half_d)
        x, y = surface.x + c * u - s * v, surface.y + s * u + c * v
        if all(math.hypot(x - tx, y - ty) > r + tr + GAP_M for tx, ty, tr in taken):
            return x, y, float(rng.uniform(0, 360))
    return None


class _Placer:
    def __init__(self, world: World, rng: np.random.Generator) -> None:
        self.world, self.rng = world, rng
        self.surfaces = world.surfaces()
        self.next_instance = 1

    def place(
        self,
        cls: ObjectClass,
        occupied: dict[str, list[tuple[float, float, float]]],
        surfaces: list[Surface] | None = None,
    ) -> Placement | None:
        options = [s for s in (surfaces or self.surfaces) if _fits(cls, s)]
        order = self.rng.permutation(len(options))
        for k in order:
            surface = options[int(k)]
            spot = _sample_on(self.rng, cls, surface, occupied.setdefault(surface.id, []))
            if spot is not None:
                occupied[surface.id].append((spot[0], spot[1], footprint_radius(cls)))
                placement = Placement(
                    self.next_instance, surface.id, spot[0], spot[1], surface.height, spot[2]
                )
                self.next_instance += 1
                return placement
        return None


def arranged(world: World, objects: list[SimObject], placer: _Placer) -> dict[int, Placement]:
    """The placements of the world's arrangements (``sim.world.Arrangement``): each item takes
    the next object of its class; an item ``on`` another stands on its top."""
    by_class: dict[str, list[SimObject]] = {}
    for obj in objects:
        by_class.setdefault(obj.class_name, []).append(obj)
    surfaces = {s.id: s for s in placer.surfaces}
    sizes = {c.name: c.size for c in world.classes}
    out: dict[int, Placement] = {}
    for arrangement in world.arrangements:
        surface = surfaces[arrangement.surface]
        turn = math.radians(surface.yaw_deg + arrangement.yaw_deg)
        c, s = math.cos(turn), math.sin(turn)
        tops: list[float] = []
        for item in arrangement.items:
            obj = by_class[item.class_name].pop(0)
            z = surface.height if item.on is None else tops[item.on]
            tops.append(z + sizes[item.class_name][2])
            out[obj.object_id] = Placement(
                placer.next_instance, surface.id, surface.x + c * item.dx - s * item.dy,
                surface.y + s * item.dx + c * item.dy, z,
                (surface.yaw_deg + arrangement.yaw_deg + item.yaw_deg) % 360.0,
            )  # fmt: skip
            placer.next_instance += 1
    return out


def build_scenario(world: World) -> Scenario:
    """Deterministic for the world's seed. Arranged objects (``arranged``) never change."""
    rng = np.random.default_rng(world.seed)
    objects: list[SimObject] = []
    for ci, cls in enumerate(world.classes):
        for _ in range(cls.instances):
            objects.append(SimObject(len(objects) + 1, ci, cls.name))
    placer = _Placer(world, rng)
    dyn = world.dynamics
    occupied: dict[str, list[tuple[float, float, float]]] = {}
    fixed = arranged(world, objects, placer)
    for oid, spot in fixed.items():
        radius = footprint_radius(world.classes[objects[oid - 1].class_index])
        occupied.setdefault(spot.surface, []).append((spot.x, spot.y, radius))
    first: dict[int, Placement] = dict(fixed)
    for obj in objects:
        cls = world.classes[obj.class_index]
        if obj.object_id in fixed:
            continue
        if cls.movable and rng.random() < dyn.appear:
            continue  # starts absent, may appear later
        p = placer.place(cls, occupied)
        if p is not None:
            first[obj.object_id] = p
    sessions = [first]
    changes: list[dict[str, list[int]]] = []
    for _ in range(1, world.sessions):
        prev = sessions[-1]
        now: dict[int, Placement] = {}
        occupied = {}
        for oid, p in prev.items():  # what stays reserves its place first
            occupied.setdefault(p.surface, []).append(
                (p.x, p.y, footprint_radius(world.classes[objects[oid - 1].class_index]))
            )
        change: dict[str, list[int]] = {"moved": [], "disappeared": [], "appeared": []}
        decisions = {}
        for obj in objects:
            cls = world.classes[obj.class_index]
            roll = rng.random()
            if obj.object_id in prev:
                if not cls.movable or obj.object_id in fixed:
                    decisions[obj.object_id] = "stay"
                elif roll < dyn.disappear:
                    decisions[obj.object_id] = "disappear"
                elif roll < dyn.disappear + dyn.move_same_surface:
                    decisions[obj.object_id] = "move_same"
                elif roll < dyn.disappear + dyn.move_same_surface + dyn.move_other_surface:
                    decisions[obj.object_id] = "move_other"
                else:
                    decisions[obj.object_id] = "stay"
            else:
                decisions[obj.object_id] = (
                    "appear" if cls.movable and roll < dyn.appear else "absent"
                )
        for obj in objects:
            oid, decision = obj.object_id, decisions[obj.object_id]
            cls = world.classes[obj.class_index]
            if decision == "stay":
                now[oid] = prev[oid]
            elif decision == "disappear":
                change["disappeared"].append(oid)
            elif decision in ("move_same", "move_other", "appear"):
                if decision == "move_same":
                    choices = [s for s in placer.surfaces if s.id == prev[oid].surface]
                elif decision == "move_other":
                    choices = [s for s in placer.surfaces if s.id != prev[oid].surface]
                else:
                    choices = None
                p = placer.place(cls, occupied, choices)
                if p is None:  # nowhere to go: it stays (or stays away)
                    if oid in prev:
                        now[oid] = prev[oid]
                    continue
                now[oid] = p
                change["appeared" if decision == "appear" else "moved"].append(oid)
        sessions.append(now)
        changes.append(change)
    return Scenario(objects, sessions, changes)
