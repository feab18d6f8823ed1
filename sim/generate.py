"""``objectworld sim generate --seed N``: a world drawn at random, for measuring on worlds the
thresholds were not chosen on. Rooms in a row, each with two to four pieces of furniture
(tables, counters, coffee tables, shelves) along its walls; classes of random shapes, sizes
and appearances, and among them deliberate confusers of four kinds:

- ``colour``: the colour of another class on another shape (a red mug, a red box);
- ``shape``: the shape and size of another class in another colour (a blue mug);
- ``print``: the print of another box a few centimetres larger or smaller;
- ``size``: the shape and colour of another class, 10-20% larger or smaller.

Deterministic for the seed: the same seed gives the same TOML text."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

CONFUSER_KINDS = ("colour", "shape", "print", "size")
#: (width, depth, height) ranges in metres per shape; widths of mugs include the handle
SIZE_RANGES: dict[str, tuple[tuple[float, float], tuple[float, float], tuple[float, float]]] = {
    "box": ((0.08, 0.26), (0.06, 0.18), (0.06, 0.30)),
    "cylinder": ((0.06, 0.12), (0.06, 0.12), (0.08, 0.22)),
    "mug": ((0.10, 0.13), (0.075, 0.095), (0.08, 0.12)),
    "bowl": ((0.12, 0.22), (0.12, 0.22), (0.05, 0.10)),
    "bottle": ((0.06, 0.09), (0.06, 0.09), (0.18, 0.30)),
    "cone": ((0.08, 0.16), (0.08, 0.16), (0.10, 0.25)),
    "sphere": ((0.07, 0.14), (0.07, 0.14), (0.07, 0.14)),
    "book": ((0.15, 0.26), (0.11, 0.19), (0.02, 0.05)),
}
ROUND = ("cylinder", "bowl", "bottle", "cone", "sphere")
#: Colours named, so that the world file reads well; drawn at random per class.
PALETTE = {
    "red": (190, 30, 35), "blue": (35, 65, 170), "green": (35, 140, 60),
    "yellow": (235, 200, 40), "orange": (240, 120, 30), "white": (235, 235, 230),
    "black": (35, 35, 40), "grey": (140, 140, 145), "brown": (120, 75, 40),
    "purple": (120, 50, 150), "pink": (230, 140, 170), "teal": (30, 140, 140),
}  # fmt: skip
FURNITURE_KINDS = ("table", "table", "counter", "coffee_table", "shelf")
#: draws of an appearance not yet used on a shape before one is taken as it is (more
#: classes than shapes x colours cannot all look different)
REDRAWS = 50


@dataclass(frozen=True)
class GeneratedClass:
    name: str
    shape: str
    size: tuple[float, float, float]
    appearance: dict[str, Any]
    instances: int
    confuses: str | None = None  # the class it was made to be confused with
    confuser: str | None = None  # CONFUSER_KINDS


def _size(rng: np.random.Generator, shape: str) -> tuple[float, float, float]:
    (w0, w1), (d0, d1), (h0, h1) = SIZE_RANGES[shape]
    w, d, h = rng.uniform(w0, w1), rng.uniform(d0, d1), rng.uniform(h0, h1)
    if shape in ("cylinder", "bottle", "cone", "bowl"):
        d = w  # round in plan
    if shape == "sphere":
        d = h = w
    if shape == "mug":
        w = max(w, d + 0.02)  # the handle sticks out
    return (round(float(w), 3), round(float(d), 3), round(float(h), 3))


def _appearance(rng: np.random.Generator, shape: str) -> tuple[dict[str, Any], list[str]]:
    """A random appearance and the colour names it uses."""
    names = list(PALETTE)
    kinds = {"box": ("solid", "print", "two_tone"), "book": ("two_tone", "solid"),
             "cylinder": ("label", "solid", "stripes"), "bottle": ("label", "solid"),
             "mug": ("solid", "two_tone"), "bowl": ("solid",), "cone": ("stripes", "solid"),
             "sphere": ("solid",)}[shape]  # fmt: skip
    kind = str(rng.choice(kinds))
    count = {"solid": 1, "two_tone": 2, "stripes": 2, "label": 3, "print": 3}[kind]
    picked = [str(c) for c in rng.choice(names, size=count, replace=False)]
    return _appearance_of(kind, picked, rng), picked


def _appearance_of(kind: str, colours: list[str], rng: np.random.Generator) -> dict[str, Any]:
    app: dict[str, Any] = {"kind": kind, "colors": [list(PALETTE[c]) for c in colours]}
    if kind == "two_tone":
        app["split"] = round(float(rng.uniform(0.3, 0.8)), 2)
    if kind == "stripes":
        app["period_m"] = round(float(rng.uniform(0.02, 0.05)), 3)
    if kind == "label":
        lo = float(rng.uniform(0.1, 0.3))
        app["band"] = [round(lo, 2), round(float(rng.uniform(lo + 0.3, 0.9)), 2)]
    return app


def _recolour(app: dict[str, Any], rng: np.random.Generator, avoid: list[list[int]]) -> dict:
    """The same appearance kind with colours none of which ``avoid`` has."""
    free = [c for c, v in PALETTE.items() if list(v) not in avoid]
    colours = [str(c) for c in rng.choice(free, size=len(app["colors"]), replace=False)]
    return {**app, "colors": [list(PALETTE[c]) for c in colours]}


def _scaled(size: tuple[float, float, float], factor: float) -> tuple[float, float, float]:
    return (round(size[0] * factor, 3), round(size[1] * factor, 3), round(size[2] * factor, 3))


def generate_classes(rng: np.random.Generator, count: int, objects: int) -> list[GeneratedClass]:
    """``count`` classes, about a third of them confusers of an earlier one (each kind in
    turn), holding ``objects`` instances between them (1-6 a class)."""
    if count < 2 or objects < count or objects > 6 * count:
        raise ValueError("need at least 2 classes and 1-6 objects a class")
    base_count = count - count // 3
    classes: list[GeneratedClass] = []
    used_names: set[str] = set()

    def taken(shape: str, colour: list[int]) -> bool:
        """Whether a class has this shape and main colour already. Only the print and size
        confusers may (made on purpose): drawn freely, two white mugs came out 3-7 % apart
        in size, closer than any confuser, and no descriptor tells such classes apart."""
        return any(c.shape == shape and c.appearance["colors"][0] == colour for c in classes)

    def name_for(shape: str, colours: list[str]) -> str:
        base = f"{colours[0]} {shape}"
        name, k = base, 2
        while name in used_names:
            name, k = f"{base} {k}", k + 1
        used_names.add(name)
        return name

    for k in range(base_count):
        # the first is a printed box, so that the print confuser has one to copy
        shape = "box" if k == 0 else str(rng.choice(list(SIZE_RANGES)))
        app, colours = _appearance(rng, shape)
        if k == 0:
            colours = [str(c) for c in rng.choice(list(PALETTE), size=3, replace=False)]
            app = _appearance_of("print", colours, rng)
        for _ in range(REDRAWS):
            if not taken(shape, app["colors"][0]):
                break
            app, colours = _appearance(rng, shape)
        classes.append(GeneratedClass(name_for(shape, colours), shape, _size(rng, shape), app, 1))
    for k in range(count - base_count):
        kind = CONFUSER_KINDS[k % len(CONFUSER_KINDS)]
        boxes = [c for c in classes[:base_count] if c.shape == "box"]
        source = boxes[int(rng.integers(len(boxes)))] if kind == "print" else classes[
            int(rng.integers(base_count))]  # fmt: skip
        colour_names = [n for c in source.appearance["colors"] for n, v in PALETTE.items()
                        if list(v) == c]  # fmt: skip
        if kind == "colour":
            # another shape, round if the source is flat-sided and the other way round
            colour = source.appearance["colors"][0]
            other = [s for s in SIZE_RANGES
                     if s != source.shape and (s in ROUND) != (source.shape in ROUND)]  # fmt: skip
            shape = str(rng.choice([s for s in other if not taken(s, colour)] or other))
            app = {"kind": "solid", "colors": [colour]}
            made = GeneratedClass(name_for(shape, colour_names[:1]), shape, _size(rng, shape),
                                  app, 1, source.name, kind)  # fmt: skip
        elif kind == "shape":
            app = _recolour(source.appearance, rng, source.appearance["colors"])
            for _ in range(REDRAWS):
                if not taken(source.shape, app["colors"][0]):
                    break
                app = _recolour(source.appearance, rng, source.appearance["colors"])
            named = [n for c in app["colors"] for n, v in PALETTE.items() if list(v) == c]
            made = GeneratedClass(name_for(source.shape, named), source.shape, source.size,
                                  app, 1, source.name, kind)  # fmt: skip
        elif kind == "print":
            grow = float(rng.uniform(0.025, 0.05)) * float(rng.choice([-1, 1]))
            size = source.size
            h = round(max(size[2] + grow, 0.04), 3)
            made = GeneratedClass(name_for("box", colour_names[:1] + ["print"]), "box",
                                  (size[0], size[1], h), source.appearance, 1, source.name,
                                  kind)  # fmt: skip
        else:  # size: 10-20% apart
            factor = float(rng.uniform(1.1, 1.2))
            factor = factor if rng.random() < 0.5 else 1 / factor
            made = GeneratedClass(name_for(source.shape, colour_names[:1] + ["sized"]),
                                  source.shape, _scaled(source.size, factor), source.appearance,
                                  1, source.name, kind)  # fmt: skip
        classes.append(made)
    # share the objects out: each class one, the rest at random (at most 6)
    counts = np.ones(len(classes), dtype=int)
    for _ in range(objects - len(classes)):
        open_ = np.flatnonzero(counts < 6)
        counts[int(rng.choice(open_))] += 1
    return [GeneratedClass(c.name, c.shape, c.size, c.appearance, int(n), c.confuses,
                           c.confuser) for c, n in zip(classes, counts, strict=True)]  # fmt: skip


def generate_world(
    seed: int, *, classes: int = 16, objects: int = 50, sessions: int = 6, rooms: int = 3
) -> dict[str, Any]:
    """A world as the dictionary ``sim.world.parse_world`` reads."""
    rng = np.random.default_rng([seed, 21])
    out_rooms: list[dict[str, Any]] = []
    furniture: list[dict[str, Any]] = []
    for r in range(rooms):
        width, depth = float(rng.uniform(4.0, 6.0)), float(rng.uniform(3.5, 5.0))
        x0 = float(sum(room["width"] for room in out_rooms))
        name = f"room-{r + 1}"
        out_rooms.append({"name": name, "x": round(x0, 2), "y": 0.0, "width": round(width, 2),
                          "depth": round(depth, 2),
                          "floor_color": [int(v) for v in rng.integers(90, 160, 3)],
                          "wall_color": [int(v) for v in rng.integers(190, 235, 3)]})  # fmt: skip
        walls = rng.permutation(4)[: int(rng.integers(2, 5))]
        for k, wall in enumerate(walls):
            kind = str(rng.choice(FURNITURE_KINDS))
            fw = float(rng.uniform(0.9, 1.6)) if kind != "shelf" else float(rng.uniform(0.9, 1.3))
            fd = {"table": (0.7, 0.9), "counter": (0.5, 0.65), "coffee_table": (0.5, 0.7),
                  "shelf": (0.32, 0.4)}[kind]  # fmt: skip
            fdep = float(rng.uniform(*fd))
            # against the wall, facing the room (local -y towards the room's inside)
            cx, cy = x0 + width / 2, depth / 2
            along = float(rng.uniform(-0.25, 0.25))
            yaw, (x, y) = [
                (0.0, (cx + along * width, fdep / 2 + 0.05)),
                (180.0, (cx + along * width, depth - fdep / 2 - 0.05)),
                (90.0, (x0 + width - fdep / 2 - 0.05, cy + along * depth)),
                (-90.0, (x0 + fdep / 2 + 0.05, cy + along * depth)),
            ][int(wall)]
            if kind == "shelf":
                yaw = (yaw + 180.0) % 360.0 - 180.0  # a shelf opens towards local -y
            entry: dict[str, Any] = {
                "name": f"{name}-{kind.replace('_', '-')}-{k + 1}", "kind": kind, "room": name,
                "x": round(x, 2), "y": round(y, 2), "yaw_deg": yaw, "width": round(fw, 2),
                "depth": round(fdep, 2),
                "color": [int(v) for v in rng.integers(60, 210, 3)],
            }  # fmt: skip
            if kind == "shelf":
                first = float(rng.uniform(0.3, 0.45))
                entry["levels"] = [round(first, 2), round(first + 0.42, 2)]
            else:
                entry["height"] = round(
                    float(rng.uniform(*{"table": (0.72, 0.78), "counter": (0.85, 0.92),
                                        "coffee_table": (0.38, 0.45)}[kind])), 2)  # fmt: skip
            furniture.append(entry)
    made = generate_classes(rng, classes, objects)
    return {
        "name": f"generated-{seed}",
        "seed": int(seed),
        "sessions": int(sessions),
        "dynamics": {"move_same_surface": 0.12, "move_other_surface": 0.08,
                     "disappear": 0.05, "appear": 0.05},  # fmt: skip
        "robot": {"views_per_surface": [2, 4], "distance_m": [0.8, 2.5]},
        "rooms": out_rooms,
        "furniture": furniture,
        "classes": [
            {"name": c.name, "shape": c.shape, "size": list(c.size), "instances": c.instances,
             "appearance": c.appearance,
             **({"confuses": c.confuses, "confuser": c.confuser} if c.confuses else {})}
            for c in made
        ],  # fmt: skip
    }


def to_toml(world: dict[str, Any]) -> str:
    """The world as TOML text (the subset of TOML the world files use)."""
    lines = [f"# generated by `objectworld sim generate --seed {world['seed']}`"]
    for key in ("name", "seed", "sessions"):
        lines.append(f"{key} = {_value(world[key])}")
    for table in ("dynamics", "robot"):
        lines += ["", f"[{table}]"] + [f"{k} = {_value(v)}" for k, v in world[table].items()]
    for array in ("rooms", "furniture", "classes"):
        for item in world[array]:
            lines += ["", f"[[{array}]]"] + [f"{k} = {_value(v)}" for k, v in item.items()]
    return "\n".join(lines) + "\n"


def _value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, float):
        return repr(round(v, 4)) if math.isfinite(v) else "0.0"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, list):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{k} = {_value(x)}" for k, x in v.items()) + " }"
    raise TypeError(f"cannot write {v!r} as TOML")
