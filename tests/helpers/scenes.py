"""Constructed scenes rendered with the simulator: a table in a room, chosen objects at
chosen places, seen from chosen viewpoints (real ray-cast geometry with Kinect noise)."""

from __future__ import annotations

import json
from dataclasses import dataclass
from datetime import UTC, datetime, timedelta
from typing import Any

import numpy as np

from models.images import encode_color_png, encode_depth_png
from sim.importer import pose_dict
from sim.patrol import look_at
from sim.render import Rendered, SessionScene
from sim.scenario import Placement
from sim.world import CameraSpec, World, parse_world
from worker.pipeline import (
    FrameGeometry,
    PipelineConfig,
    find_segments,
    frame_geometry,
    observe_planes,
    update_plane_state,
)
from worker.planes import PlaneState

TABLE_HEIGHT = 0.75
TABLE = {"x": 2.5, "y": 2.0, "width": 1.4, "depth": 0.9}

BOX = {
    "shape": "box",
    "size": [0.2, 0.1, 0.3],
    "appearance": {"kind": "print", "colors": [[230, 190, 40], [200, 40, 40], [40, 60, 160]]},
}
RED_MUG = {
    "shape": "mug",
    "size": [0.11, 0.08, 0.10],
    "appearance": {"kind": "solid", "colors": [[190, 30, 35]]},
}
BLUE_MUG = {
    "shape": "mug",
    "size": [0.11, 0.08, 0.10],
    "appearance": {"kind": "solid", "colors": [[30, 60, 170]]},
}
BOWL = {
    "shape": "bowl",
    "size": [0.18, 0.18, 0.08],
    "appearance": {"kind": "solid", "colors": [[235, 235, 230]]},
}


def table_world(classes: dict[str, dict[str, Any]], *, seed: int = 3) -> World:
    return parse_world(
        {
            "name": "scene",
            "seed": seed,
            "sessions": 1,
            "rooms": [{"name": "room", "x": 0.0, "y": 0.0, "width": 5.0, "depth": 4.0}],
            "furniture": [
                {"name": "table", "kind": "table", "room": "room", "height": TABLE_HEIGHT, **TABLE}
            ],
            "classes": [{"name": name, "instances": 1, **spec} for name, spec in classes.items()],
        }
    )


@dataclass
class Shot:
    rendered: Rendered
    camera: CameraSpec
    pose: np.ndarray  # true pose (also the one posted unless perturbed)


def render(
    world: World,
    objects: dict[int, tuple[int, float, float, float] | tuple[int, float, float, float, float]],
    eye: tuple[float, float, float],
    target: tuple[float, float, float] | None = None,
    *,
    seed: int = 0,
    camera: CameraSpec | None = None,
) -> Shot:
    """Objects as {object_id: (class index, x, y, yaw_deg[, z])} seen from ``eye``: on the
    table, or with their base at height ``z`` (standing on another object)."""
    placements = {
        oid: Placement(oid, "table", o[1], o[2], o[4] if len(o) > 4 else TABLE_HEIGHT, o[3])
        for oid, o in objects.items()
    }
    class_of = {oid: o[0] for oid, o in objects.items()}
    scene = SessionScene(world, placements, class_of, 0)
    camera = camera or world.camera
    pose = look_at(
        np.asarray(eye, float), np.asarray(target or (TABLE["x"], TABLE["y"], TABLE_HEIGHT), float)
    )
    return Shot(scene.render(pose, camera, np.random.default_rng(seed)), camera, pose)


def geometry_and_planes(
    shot: Shot, config: PipelineConfig | None = None
) -> tuple[FrameGeometry, list[PlaneState]]:
    """The pipeline's geometry of a shot and the planes it finds in it, from no planes."""
    config = config or PipelineConfig()
    c = shot.camera
    geom = frame_geometry(shot.rendered.color, shot.rendered.depth_mm, 1000.0,
                          (c.fx, c.fy, c.cx, c.cy), shot.pose, config)  # fmt: skip
    ids = iter(range(1, 100))
    planes = update_plane_state([], observe_planes(geom, config), lambda: next(ids), config)
    return geom, planes.planes


def segment_objects(shot: Shot, config: PipelineConfig | None = None) -> list[dict[int, int]]:
    """Per segment the pipeline finds in a shot (from no planes), the pixels of each true
    object it holds (the background left out)."""
    config = config or PipelineConfig()
    geom, planes = geometry_and_planes(shot, config)
    truth = shot.rendered.object_ids[:: geom.scale, :: geom.scale].reshape(-1)
    out = []
    for mask in find_segments(geom, planes, config):
        values, counts = np.unique(truth[mask.pixels], return_counts=True)
        out.append({int(v): int(n) for v, n in zip(values, counts, strict=True) if v})
    return out


def frame_parts(
    shot: Shot,
    frame_id: str,
    *,
    map_id: str = "scene",
    seconds: float = 0.0,
    pose: np.ndarray | None = None,
    robot_id: str = "r1",
) -> dict[str, Any]:
    """Keyword arguments for ``TestClient.post`` of this shot as a frame."""
    stamp = datetime(2026, 12, 14, 9, 0, tzinfo=UTC) + timedelta(seconds=seconds)
    meta = {
        "robot_id": robot_id,
        "map_id": map_id,
        "frame_id": frame_id,
        "stamp": stamp.isoformat(),
        "intrinsics": shot.camera.intrinsics(),
        "depth_scale": 1000.0,
        "pose": pose_dict(shot.pose if pose is None else pose),
    }
    return {
        "data": {"meta": json.dumps(meta)},
        "files": {
            "color": ("c.png", encode_color_png(shot.rendered.color), "image/png"),
            "depth": ("d.png", encode_depth_png(shot.rendered.depth_mm), "image/png"),
        },
    }


def post_shot(api: Any, shot: Shot, frame_id: str, seconds: float = 0.0, **kw: Any) -> Any:
    """POST the shot as a frame through the harness's API (``frame_parts``); asserts the 202
    and returns its answer (state, keyframe decision, job id or null)."""
    r = api.http.post("/v1/frames", headers=api.headers("robot"),
                      **frame_parts(shot, frame_id, seconds=seconds, **kw))  # fmt: skip
    assert r.status_code == 202, r.text
    return r.json()
