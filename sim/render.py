"""CPU ray casting of a session's scene with Open3D's RaycastingScene: colour with Lambertian
shading and per-session lighting, noisy Kinect depth, and the per-pixel object-id image."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import open3d as o3d

from sim.appearance import albedo, class_seed, textured
from sim.meshes import Mesh, box, furniture_meshes, object_mesh
from sim.scenario import Placement
from sim.sensor import noisy_depth_mm
from sim.world import CameraSpec, World

WALL_M = 0.05


@dataclass(frozen=True)
class Lighting:
    direction: np.ndarray  # unit vector towards the light
    gain: float
    tint: np.ndarray  # per-channel white balance
    ambient: float = 0.55  # indoor light comes from many directions


@dataclass(frozen=True)
class Rendered:
    color: np.ndarray  # (H, W, 3) uint8 RGB
    depth_mm: np.ndarray  # (H, W) uint16, noisy, 0 = no reading
    true_depth_m: np.ndarray  # (H, W) float32, inf = nothing hit
    object_ids: np.ndarray  # (H, W) uint16, 0 = not an object


def session_lighting(seed: int, session: int) -> Lighting:
    """Indoor light: ceiling lights from high up in a direction fixed for the world, and per
    session a little variation in direction (+-20 deg), brightness (0.92-1.06) and colour
    (+-3% per channel), as daylight through the windows changes between visits."""
    base = np.random.default_rng([seed, 7]).uniform(0, 2 * math.pi)
    rng = np.random.default_rng([seed, session, 7])
    az = base + math.radians(rng.uniform(-20, 20))
    el = math.radians(rng.uniform(65, 85))
    direction = np.array([math.cos(az) * math.cos(el), math.sin(az) * math.cos(el), math.sin(el)])
    return Lighting(direction, float(rng.uniform(0.92, 1.06)), rng.uniform(0.97, 1.03, 3))


def _yaw_matrix(yaw_deg: float) -> np.ndarray:
    c, s = math.cos(math.radians(yaw_deg)), math.sin(math.radians(yaw_deg))
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


@dataclass
class _Part:
    kind: str  # "object" | "static"
    rotation: np.ndarray  # local -> map
    translation: np.ndarray
    object_id: int = 0
    class_index: int = -1
    color: tuple[int, int, int] = (128, 128, 128)
    seed: int = 0


class SessionScene:
    """Every static part of the world plus the objects present in one session."""

    def __init__(
        self, world: World, placements: dict[int, Placement], class_of: dict[int, int], session: int
    ) -> None:
        self.world = world
        self.lighting = session_lighting(world.seed, session)
        self.scene = o3d.t.geometry.RaycastingScene()
        self.parts: dict[int, _Part] = {}
        self._meshes: dict[int, Mesh] = {}
        for room in world.rooms:
            self._add_room(room)
        for f in world.furniture:
            rot = _yaw_matrix(f.yaw_deg)
            for mesh in furniture_meshes(f.kind, f.width, f.depth, f.height, f.levels):
                self._add(
                    mesh,
                    _Part(
                        "static",
                        rot,
                        np.array([f.x, f.y, 0.0]),
                        color=f.color,
                        seed=class_seed(f.name),
                    ),
                )
        for object_id, p in placements.items():
            ci = class_of[object_id]
            cls = world.classes[ci]
            self._add(
                object_mesh(cls.shape, cls.size),
                _Part("object", _yaw_matrix(p.yaw_deg), np.array([p.x, p.y, p.z]), object_id, ci),
            )

    def _add_room(self, room) -> None:  # noqa: ANN001
        cx, cy = room.x + room.width / 2, room.y + room.depth / 2
        ident = np.eye(3)
        floor = box(room.width, room.depth, 0.01, z0=-0.01)
        self._add(
            floor,
            _Part(
                "static",
                ident,
                np.array([cx, cy, 0.0]),
                color=room.floor_color,
                seed=class_seed(room.name + "/floor"),
            ),
        )
        walls = [
            (box(room.width + 2 * WALL_M, WALL_M, room.height), (cx, room.y - WALL_M / 2)),
            (
                box(room.width + 2 * WALL_M, WALL_M, room.height),
                (cx, room.y + room.depth + WALL_M / 2),
            ),  # noqa: E501
            (box(WALL_M, room.depth, room.height), (room.x - WALL_M / 2, cy)),
            (box(WALL_M, room.depth, room.height), (room.x + room.width + WALL_M / 2, cy)),
        ]
        for mesh, (x, y) in walls:
            self._add(
                mesh,
                _Part(
                    "static",
                    ident,
                    np.array([x, y, 0.0]),
                    color=room.wall_color,
                    seed=class_seed(room.name + "/wall"),
                ),
            )

    def _add(self, mesh: Mesh, part: _Part) -> None:
        verts, tris = mesh
        world_verts = verts @ part.rotation.T + part.translation
        tmesh = o3d.t.geometry.TriangleMesh()
        # the open3d stubs reject plain ndarrays, which Tensor accepts
        tmesh.vertex.positions = o3d.core.Tensor(world_verts.astype(np.float32))  # type: ignore[call-overload]
        tmesh.triangle.indices = o3d.core.Tensor(tris.astype(np.int32))  # type: ignore[call-overload]
        geometry_id = int(self.scene.add_triangles(tmesh))
        self.parts[geometry_id] = part

    def render(
        self, camera_to_map: np.ndarray, camera: CameraSpec, rng: np.random.Generator
    ) -> Rendered:  # noqa: E501
        """Render from the true camera pose (map <- camera optical frame)."""
        h, w = camera.height, camera.width
        v, u = np.mgrid[0:h, 0:w].astype(np.float32)
        cam_dirs = np.stack(
            [(u - camera.cx) / camera.fx, (v - camera.cy) / camera.fy, np.ones_like(u)], axis=-1
        ).reshape(-1, 3)
        rot = camera_to_map[:3, :3].astype(np.float32)
        dirs = cam_dirs @ rot.T  # camera z = 1, so t_hit is the z depth
        origins = np.broadcast_to(camera_to_map[:3, 3].astype(np.float32), dirs.shape)
        rays = o3d.core.Tensor(np.hstack([origins, dirs]).astype(np.float32))  # type: ignore[call-overload]
        result = self.scene.cast_rays(rays)
        t_hit = result["t_hit"].numpy()
        geometry = result["geometry_ids"].numpy().astype(np.int64)
        normals = result["primitive_normals"].numpy().astype(np.float64)
        hit = np.isfinite(t_hit)
        points = origins + dirs * np.where(hit, t_hit, 0.0)[:, None]

        unit = dirs / np.linalg.norm(dirs, axis=1, keepdims=True)
        normals = normals / np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-9)
        facing = np.sum(normals * unit, axis=1)
        normals[facing > 0] *= -1  # towards the camera
        cos_incidence = np.abs(facing)

        base = np.zeros((h * w, 3))
        object_ids = np.zeros(h * w, dtype=np.uint16)
        invalid = np.iinfo(np.uint32).max
        for geometry_id in np.unique(geometry[hit]):
            if geometry_id == invalid:
                continue
            part = self.parts[int(geometry_id)]
            sel = hit & (geometry == geometry_id)
            if part.kind == "object":
                cls = self.world.classes[part.class_index]
                local = (points[sel] - part.translation) @ part.rotation
                base[sel] = albedo(cls.appearance, local, cls.size[2], class_seed(cls.name))
                object_ids[sel] = part.object_id
            else:
                base[sel] = textured(part.color, points[sel], part.seed)
        light = self.lighting
        diffuse = np.clip(normals @ light.direction, 0.0, 1.0)
        shade = light.ambient + (1 - light.ambient) * diffuse
        rgb = base * shade[:, None] * light.gain * light.tint[None, :]
        rgb += rng.normal(0.0, 0.008, rgb.shape)  # sensor noise
        color = np.clip(np.rint(rgb * 255), 0, 255).astype(np.uint8).reshape(h, w, 3)
        color[~hit.reshape(h, w)] = 0

        true_depth = np.where(hit, t_hit, np.inf).astype(np.float32).reshape(h, w)
        depth_mm = noisy_depth_mm(true_depth, cos_incidence.reshape(h, w), rng)
        return Rendered(color, depth_mm, true_depth, object_ids.reshape(h, w))
