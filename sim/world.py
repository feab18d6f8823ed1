"""World description: rooms, furniture with supporting surfaces, object classes and how
objects change between patrol sessions. Loaded from a TOML file; every error names its key.

A class is a shape + size + appearance with 1-6 identical instances (same product, as in
Mason 2014 Sec. III). Furniture kinds: ``table``, ``coffee_table``, ``counter``, ``shelf``.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

SHAPES = ("box", "cylinder", "mug", "bowl", "bottle", "cone", "sphere", "book")
APPEARANCES = ("solid", "two_tone", "stripes", "label", "print")
FURNITURE = ("table", "coffee_table", "counter", "shelf")
WORLDS_DIR = Path(__file__).resolve().parent / "worlds"


class WorldError(ValueError):
    """The world file is invalid; ``key`` names the offending entry."""

    def __init__(self, key: str, message: str) -> None:
        super().__init__(f"{key}: {message}")
        self.key = key


@dataclass(frozen=True)
class Appearance:
    kind: str
    colors: tuple[tuple[int, int, int], ...]
    period_m: float = 0.03  # stripes
    split: float = 0.5  # two_tone: fraction of the height where the colour changes
    band: tuple[float, float] = (0.3, 0.7)  # label: band of the height, as fractions


@dataclass(frozen=True)
class ObjectClass:
    name: str
    shape: str
    size: tuple[float, float, float]  # width (x), depth (y), height (z) in metres
    appearance: Appearance
    instances: int
    movable: bool = True


@dataclass(frozen=True)
class Room:
    name: str
    x: float
    y: float
    width: float
    depth: float
    height: float = 2.6
    floor_color: tuple[int, int, int] = (120, 120, 125)
    wall_color: tuple[int, int, int] = (225, 222, 210)


@dataclass(frozen=True)
class Furniture:
    name: str
    kind: str
    room: str
    x: float  # centre, map frame
    y: float
    yaw_deg: float
    width: float
    depth: float
    height: float  # top surface (shelf: top board)
    levels: tuple[float, ...] = ()  # shelf boards, heights in metres
    color: tuple[int, int, int] = (150, 110, 70)


@dataclass(frozen=True)
class Surface:
    """A horizontal supporting surface objects can stand on (a table top, a shelf board)."""

    id: str
    furniture: str
    room: str
    x: float
    y: float
    yaw_deg: float
    width: float
    depth: float
    height: float
    clearance: float  # free height above (shelves); large for tops
    front_deg: float | None = None  # shelves are seen from the open side only (map azimuth)


@dataclass(frozen=True)
class ArrangedItem:
    """One object of an arrangement: its class, its offset in the arrangement's frame, and
    the earlier item it stands on (None: on the surface)."""

    class_name: str
    dx: float
    dy: float
    yaw_deg: float = 0.0
    on: int | None = None


@dataclass(frozen=True)
class Arrangement:
    """Objects put down together and never moved: a stack, a row of touching cans, a pile.
    Offsets are metres from the surface's centre along its own axes, turned by ``yaw_deg``."""

    surface: str
    items: tuple[ArrangedItem, ...]
    yaw_deg: float = 0.0


@dataclass(frozen=True)
class Dynamics:
    """Per session and object: probabilities of each change (Mason 2012 change types)."""

    move_same_surface: float = 0.15
    move_other_surface: float = 0.1
    disappear: float = 0.05
    appear: float = 0.05  # an absent object comes back


@dataclass(frozen=True)
class CameraSpec:
    width: int = 640
    height: int = 480
    fx: float = 525.0
    fy: float = 525.0
    cx: float = 319.5
    cy: float = 239.5

    def scaled(self, width: int, height: int) -> CameraSpec:
        sx, sy = width / self.width, height / self.height
        return CameraSpec(
            width,
            height,
            self.fx * sx,
            self.fy * sy,
            (self.cx + 0.5) * sx - 0.5,
            (self.cy + 0.5) * sy - 0.5,
        )

    def intrinsics(self) -> dict[str, float | int]:
        """The frame contract's ``intrinsics`` object."""
        return dict(
            fx=self.fx, fy=self.fy, cx=self.cx, cy=self.cy, width=self.width, height=self.height
        )


@dataclass(frozen=True)
class RobotSpec:
    position_noise_m: float = 0.03
    yaw_noise_deg: float = 1.5
    camera_height_m: tuple[float, float] = (1.1, 1.5)
    distance_m: tuple[float, float] = (0.8, 3.0)
    views_per_surface: tuple[int, int] = (2, 4)
    frame_interval_s: float = 1.0


@dataclass(frozen=True)
class World:
    name: str
    seed: int
    sessions: int
    rooms: tuple[Room, ...]
    furniture: tuple[Furniture, ...]
    classes: tuple[ObjectClass, ...]
    dynamics: Dynamics = field(default_factory=Dynamics)
    camera: CameraSpec = field(default_factory=CameraSpec)
    robot: RobotSpec = field(default_factory=RobotSpec)
    start: str = "2026-11-02T09:00:00Z"
    session_spacing_h: float = 24.0
    arrangements: tuple[Arrangement, ...] = ()

    def room(self, name: str) -> Room:
        return next(r for r in self.rooms if r.name == name)

    def surfaces(self) -> list[Surface]:
        out = []
        for f in self.furniture:
            tops = f.levels or (f.height,)
            front = (f.yaw_deg - 90.0) % 360.0 if f.kind == "shelf" else None  # local -y
            for i, h in enumerate(tops):
                above = tops[i + 1] - h if i + 1 < len(tops) else 3.0
                out.append(
                    Surface(
                        f"{f.name}" + (f"/{i}" if f.levels else ""),
                        f.name,
                        f.room,
                        f.x,
                        f.y,
                        f.yaw_deg,
                        f.width,
                        f.depth,
                        h,
                        above,
                        front,
                    )
                )
        return out


# -- loading ---------------------------------------------------------------------------------
def _get(
    table: dict[str, Any], key: str, where: str, kind: type | tuple[type, ...], default: Any = ...
) -> Any:  # noqa: E501
    if key not in table:
        if default is ...:
            raise WorldError(f"{where}.{key}", "missing")
        return default
    value = table[key]
    if kind is float and isinstance(value, int) and not isinstance(value, bool):
        value = float(value)
    if not isinstance(value, kind) or isinstance(value, bool) and kind is not bool:
        raise WorldError(f"{where}.{key}", f"expected {kind}, got {value!r}")
    return value


def _color(value: Any, where: str) -> tuple[int, int, int]:
    if (
        not isinstance(value, list)
        or len(value) != 3
        or not all(isinstance(c, int) and 0 <= c <= 255 for c in value)
    ):
        raise WorldError(where, f"colour must be [r, g, b] with 0..255 integers, got {value!r}")
    return (value[0], value[1], value[2])


def _positive(value: float, where: str) -> float:
    if not value > 0:
        raise WorldError(where, f"must be positive, got {value}")
    return value


def _pair(value: Any, where: str) -> tuple[float, float]:
    if not isinstance(value, list) or len(value) != 2:
        raise WorldError(where, "expected [low, high]")
    lo, hi = float(value[0]), float(value[1])
    if lo > hi:
        raise WorldError(where, "low must not exceed high")
    return lo, hi


def _appearance(raw: dict[str, Any], where: str) -> Appearance:
    kind = _get(raw, "kind", where, str)
    if kind not in APPEARANCES:
        raise WorldError(f"{where}.kind", f"one of {APPEARANCES}, got {kind!r}")
    colors = _get(raw, "colors", where, list)
    if not colors:
        raise WorldError(f"{where}.colors", "at least one colour")
    need = {"solid": 1, "two_tone": 2, "stripes": 2, "label": 2, "print": 2}[kind]
    if len(colors) < need:
        raise WorldError(f"{where}.colors", f"{kind} needs {need} colours")
    band = raw.get("band", [0.3, 0.7])
    return Appearance(
        kind=kind,
        colors=tuple(_color(c, f"{where}.colors[{i}]") for i, c in enumerate(colors)),
        period_m=_positive(_get(raw, "period_m", where, float, 0.03), f"{where}.period_m"),
        split=_get(raw, "split", where, float, 0.5),
        band=_pair(band, f"{where}.band"),
    )


def load_world(source: str | Path) -> World:
    """A world by name (``tiny``, ``office``, ``warehouse-shelves``) or from a TOML path."""
    path = Path(source)
    if not path.suffix:
        path = WORLDS_DIR / f"{source}.toml"
    if not path.is_file():
        known = ", ".join(sorted(p.stem for p in WORLDS_DIR.glob("*.toml")))
        raise WorldError("world", f"{source} is neither a file nor a known world ({known})")
    with path.open("rb") as fh:
        try:
            raw = tomllib.load(fh)
        except tomllib.TOMLDecodeError as exc:
            raise WorldError("world", f"{path}: {exc}") from exc
    return parse_world(raw)


def parse_world(raw: dict[str, Any]) -> World:
    """A world from its parsed TOML, checked field by field (``WorldError`` names the
    field)."""
    name = _get(raw, "name", "world", str)
    rooms = _rooms(_get(raw, "rooms", "world", list))
    furniture = _furniture(_get(raw, "furniture", "world", list), {r.name for r in rooms})
    classes = _classes(_get(raw, "classes", "world", list))
    world = World(
        name=name,
        seed=_get(raw, "seed", "world", int, 0),
        sessions=_get(raw, "sessions", "world", int, 2),
        rooms=rooms,
        furniture=furniture,
        classes=classes,
        dynamics=Dynamics(**{k: float(v) for k, v in raw.get("dynamics", {}).items()}),
        camera=CameraSpec(**raw.get("camera", {})),
        robot=_robot(raw.get("robot", {})),
        start=str(raw.get("start", "2026-11-02T09:00:00Z")),
        session_spacing_h=float(raw.get("session_spacing_h", 24.0)),
    )
    arrangements = parse_arrangements(raw.get("arrangements", []), world)
    return replace(world, arrangements=arrangements) if arrangements else world


def _rooms(raw: list[Any]) -> tuple[Room, ...]:
    rooms = []
    for i, r in enumerate(raw):
        w = f"rooms[{i}]"
        rooms.append(
            Room(
                name=_get(r, "name", w, str),
                x=_get(r, "x", w, float),
                y=_get(r, "y", w, float),
                width=_positive(_get(r, "width", w, float), f"{w}.width"),
                depth=_positive(_get(r, "depth", w, float), f"{w}.depth"),
                height=_get(r, "height", w, float, 2.6),
                floor_color=_color(r.get("floor_color", [120, 120, 125]), f"{w}.floor_color"),
                wall_color=_color(r.get("wall_color", [225, 222, 210]), f"{w}.wall_color"),
            )
        )
    return tuple(rooms)


def _furniture(raw: list[Any], room_names: set[str]) -> tuple[Furniture, ...]:
    furniture = []
    for i, f in enumerate(raw):
        w = f"furniture[{i}]"
        kind = _get(f, "kind", w, str)
        if kind not in FURNITURE:
            raise WorldError(f"{w}.kind", f"one of {FURNITURE}, got {kind!r}")
        room = _get(f, "room", w, str)
        if room not in room_names:
            raise WorldError(f"{w}.room", f"unknown room {room!r}")
        levels = tuple(float(v) for v in f.get("levels", []))
        if kind == "shelf" and len(levels) < 1:
            raise WorldError(f"{w}.levels", "a shelf needs at least one board height")
        furniture.append(
            Furniture(
                name=_get(f, "name", w, str),
                kind=kind,
                room=room,
                x=_get(f, "x", w, float),
                y=_get(f, "y", w, float),
                yaw_deg=_get(f, "yaw_deg", w, float, 0.0),
                width=_positive(_get(f, "width", w, float), f"{w}.width"),
                depth=_positive(_get(f, "depth", w, float), f"{w}.depth"),
                height=_positive(
                    _get(f, "height", w, float, levels[-1] if levels else ...), f"{w}.height"
                ),
                levels=levels,
                color=_color(f.get("color", [150, 110, 70]), f"{w}.color"),
            )
        )
    return tuple(furniture)


def _classes(raw: list[Any]) -> tuple[ObjectClass, ...]:
    classes = []
    for i, c in enumerate(raw):
        w = f"classes[{i}]"
        shape = _get(c, "shape", w, str)
        if shape not in SHAPES:
            raise WorldError(f"{w}.shape", f"one of {SHAPES}, got {shape!r}")
        size = _get(c, "size", w, list)
        if len(size) != 3 or not all(isinstance(s, int | float) and s > 0 for s in size):
            raise WorldError(f"{w}.size", "expected [width, depth, height] in metres")
        count = _get(c, "instances", w, int)
        if not 1 <= count <= 6:
            raise WorldError(f"{w}.instances", "1 to 6 identical instances per class")
        classes.append(
            ObjectClass(
                name=_get(c, "name", w, str),
                shape=shape,
                size=(float(size[0]), float(size[1]), float(size[2])),
                appearance=_appearance(_get(c, "appearance", w, dict), f"{w}.appearance"),
                instances=count,
                movable=_get(c, "movable", w, bool, True),
            )
        )
    if len({c.name for c in classes}) != len(classes):
        raise WorldError("classes", "class names must be unique")
    return tuple(classes)


def _robot(rob: dict[str, Any]) -> RobotSpec:
    return RobotSpec(
        position_noise_m=float(rob.get("position_noise_m", 0.03)),
        yaw_noise_deg=float(rob.get("yaw_noise_deg", 1.5)),
        camera_height_m=_pair(rob.get("camera_height_m", [1.1, 1.5]), "robot.camera_height_m"),
        distance_m=_pair(rob.get("distance_m", [0.8, 3.0]), "robot.distance_m"),
        views_per_surface=tuple(int(v) for v in rob.get("views_per_surface", [2, 4])),  # type: ignore[arg-type]
        frame_interval_s=float(rob.get("frame_interval_s", 1.0)),
    )


def parse_arrangements(raw: Any, world: World) -> tuple[Arrangement, ...]:
    """``[[arrangements]]``: surface (a surface id: a furniture name, ``shelf/1`` for a
    board), optional ``yaw_deg``, and ``items``: each ``class``, ``dx``, ``dy``, optional
    ``yaw_deg`` and ``on`` (the index of an earlier item it stands on). A class gives at most
    its ``instances`` objects to arrangements."""
    if not isinstance(raw, list):
        raise WorldError("arrangements", "expected a list of tables")
    surfaces = {s.id for s in world.surfaces()}
    counts = {c.name: c.instances for c in world.classes}
    used: dict[str, int] = {}
    out = []
    for i, a in enumerate(raw):
        w = f"arrangements[{i}]"
        surface = _get(a, "surface", w, str)
        if surface not in surfaces:
            raise WorldError(f"{w}.surface", f"unknown surface {surface!r} ({sorted(surfaces)})")
        items = []
        for j, item in enumerate(_get(a, "items", w, list)):
            wi = f"{w}.items[{j}]"
            name = _get(item, "class", wi, str)
            if name not in counts:
                raise WorldError(f"{wi}.class", f"unknown class {name!r}")
            used[name] = used.get(name, 0) + 1
            if used[name] > counts[name]:
                raise WorldError(f"{wi}.class", f"{name!r} has only {counts[name]} instances")
            on = _get(item, "on", wi, int, None)
            if on is not None and not 0 <= on < j:
                raise WorldError(f"{wi}.on", "must name an earlier item of the arrangement")
            items.append(ArrangedItem(name, _get(item, "dx", wi, float),
                                      _get(item, "dy", wi, float),
                                      _get(item, "yaw_deg", wi, float, 0.0), on))  # fmt: skip
        if not items:
            raise WorldError(f"{w}.items", "at least one item")
        out.append(Arrangement(surface, tuple(items), _get(a, "yaw_deg", w, float, 0.0)))
    return tuple(out)
