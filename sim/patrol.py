"""The robot's patrols: per session, 2-4 viewpoints of every surface at 0.8-3 m, each with
the true camera pose and the noisy pose the robot reports; frames rendered in route order."""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass
from datetime import datetime, timedelta

import numpy as np

from sim.render import Rendered, SessionScene
from sim.scenario import Scenario, build_scenario
from sim.sensor import localization_error
from sim.world import CameraSpec, Furniture, Surface, World

ROOM_MARGIN_M = 0.3
FURNITURE_MARGIN_M = 0.25
VIEW_TRIES = 100
#: Shelves are looked at from within this many degrees of their open side.
FRONT_SPREAD_DEG = 60.0


@dataclass(frozen=True)
class View:
    session: int
    index: int  # position in the whole patrol (all sessions)
    stamp: datetime
    surface: str
    true_pose: np.ndarray  # 4x4 map <- camera optical frame
    reported_pose: np.ndarray  # what localization says

    @property
    def frame_id(self) -> str:
        return f"s{self.session}_{self.index:05d}"


def look_at(position: np.ndarray, target: np.ndarray) -> np.ndarray:
    """map <- camera optical frame (x right, y down, z forward) looking at ``target``, z up."""
    forward = target - position
    forward = forward / np.linalg.norm(forward)
    right = np.cross(forward, [0.0, 0.0, 1.0])
    if np.linalg.norm(right) < 1e-6:
        raise ValueError("cannot look straight up or down")
    right /= np.linalg.norm(right)
    down = np.cross(forward, right)
    pose = np.eye(4)
    pose[:3, :3] = np.stack([right, down, forward], axis=1)
    pose[:3, 3] = position
    return pose


def _inside_furniture(x: float, y: float, f: Furniture, margin: float) -> bool:
    c, s = math.cos(math.radians(f.yaw_deg)), math.sin(math.radians(f.yaw_deg))
    u, v = c * (x - f.x) + s * (y - f.y), -s * (x - f.x) + c * (y - f.y)
    return abs(u) < f.width / 2 + margin and abs(v) < f.depth / 2 + margin


def _viewpoint(world: World, surface: Surface, rng: np.random.Generator) -> np.ndarray | None:
    room = world.room(surface.room)
    robot = world.robot
    for _ in range(VIEW_TRIES):
        if surface.front_deg is None:
            azimuth = rng.uniform(0, 2 * math.pi)
        else:
            azimuth = math.radians(
                surface.front_deg + rng.uniform(-FRONT_SPREAD_DEG, FRONT_SPREAD_DEG)
            )
        distance = rng.uniform(*robot.distance_m)
        x = surface.x + distance * math.cos(azimuth)
        y = surface.y + distance * math.sin(azimuth)
        if not (room.x + ROOM_MARGIN_M < x < room.x + room.width - ROOM_MARGIN_M):
            continue
        if not (room.y + ROOM_MARGIN_M < y < room.y + room.depth - ROOM_MARGIN_M):
            continue
        if any(
            _inside_furniture(x, y, f, FURNITURE_MARGIN_M)
            for f in world.furniture
            if f.room == room.name
        ):
            continue
        z = rng.uniform(*robot.camera_height_m)
        target = np.array([surface.x, surface.y, surface.height]) + rng.normal(0, 0.05, 3) * [
            1,
            1,
            0,
        ]
        return look_at(np.array([x, y, z]), target)
    return None


def session_start(world: World, session: int) -> datetime:
    start = datetime.fromisoformat(world.start)
    return start + timedelta(hours=world.session_spacing_h * session)


def plan_views(world: World) -> list[View]:
    """Every view of every session, deterministic for the world's seed."""
    views: list[View] = []
    surfaces = sorted(world.surfaces(), key=lambda s: (s.room, s.x, s.y, s.height))
    for session in range(world.sessions):
        rng = np.random.default_rng([world.seed, session, 1])
        t = session_start(world, session)
        lo, hi = world.robot.views_per_surface
        for surface in surfaces:
            for _ in range(int(rng.integers(lo, hi + 1))):
                pose = _viewpoint(world, surface, rng)
                if pose is None:
                    continue
                reported = localization_error(
                    pose,
                    rng,
                    position_sigma_m=world.robot.position_noise_m,
                    yaw_sigma_deg=world.robot.yaw_noise_deg,
                )
                views.append(View(session, len(views), t, surface.id, pose, reported))
                t += timedelta(seconds=world.robot.frame_interval_s)
    return views


@dataclass(frozen=True)
class SimFrame:
    view: View
    camera: CameraSpec
    rendered: Rendered


def render_patrol(
    world: World,
    *,
    camera: CameraSpec | None = None,
    scenario: Scenario | None = None,
    sessions: list[int] | None = None,
) -> Iterator[SimFrame]:
    """Render every planned view (optionally only some sessions), in order."""
    scenario = scenario or build_scenario(world)
    camera = camera or world.camera
    class_of = {o.object_id: o.class_index for o in scenario.objects}
    scene: SessionScene | None = None
    current = -1
    for view in plan_views(world):
        if sessions is not None and view.session not in sessions:
            continue
        if view.session != current:
            scene = SessionScene(world, scenario.sessions[view.session], class_of, view.session)
            current = view.session
        assert scene is not None
        rng = np.random.default_rng([world.seed, view.index, 2])
        yield SimFrame(view, camera, scene.render(view.true_pose, camera, rng))
