"""The simulated robot as an HTTP client: renders its patrol and POSTs every frame with the
pose its localization reports (true pose + error), keeping the ground truth for scoring."""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field

import numpy as np

from api.client import Client
from models.frames import FrameAccepted
from models.images import encode_color_png, encode_depth_png
from sim.importer import pose_dict
from sim.patrol import SimFrame, render_patrol
from sim.scenario import Scenario, build_scenario
from sim.world import CameraSpec, World

DEPTH_SCALE = 1000.0


@dataclass(frozen=True)
class VisibleObject:
    """Ground truth of one object in one frame."""

    object_id: int
    pixels: int
    box: tuple[int, int, int, int]  # u0, v0, u1, v1 (exclusive)
    median_depth_m: float


@dataclass
class FrameTruth:
    frame_id: str
    session: int
    object_ids: np.ndarray  # (H, W) uint16
    visible: list[VisibleObject] = field(default_factory=list)


def frame_truth(frame: SimFrame) -> FrameTruth:
    ids = frame.rendered.object_ids
    depth = frame.rendered.true_depth_m
    visible = []
    for oid in np.unique(ids):
        if oid == 0:
            continue
        v, u = np.nonzero(ids == oid)
        visible.append(
            VisibleObject(
                int(oid),
                int(len(v)),
                (int(u.min()), int(v.min()), int(u.max()) + 1, int(v.max()) + 1),
                float(np.median(depth[v, u])),
            )
        )
    return FrameTruth(frame.view.frame_id, frame.view.session, ids, visible)


def frame_meta(frame: SimFrame, map_id: str, robot_id: str = "sim") -> dict[str, object]:
    return {
        "robot_id": robot_id,
        "map_id": map_id,
        "frame_id": f"{map_id}-{frame.view.frame_id}",
        "stamp": frame.view.stamp.isoformat(),
        "intrinsics": frame.camera.intrinsics(),
        "depth_scale": DEPTH_SCALE,
        "pose": pose_dict(frame.view.reported_pose),
    }


@dataclass(frozen=True)
class Upload:
    """One rendered frame as the robot POSTs it, with its ground truth."""

    meta: dict[str, object]
    color_png: bytes
    depth_png: bytes
    truth: FrameTruth


def encoded(
    frame: SimFrame, map_id: str, robot_id: str = "sim"
) -> tuple[dict[str, object], bytes, bytes]:
    """The frame as POSTed: meta, colour PNG, depth PNG."""
    return (
        frame_meta(frame, map_id, robot_id),
        encode_color_png(frame.rendered.color),
        encode_depth_png(frame.rendered.depth_mm),
    )


def upload(frame: SimFrame, map_id: str) -> Upload:
    return Upload(*encoded(frame, map_id), frame_truth(frame))


def render_uploads(
    world: World,
    *,
    map_id: str | None = None,
    camera: CameraSpec | None = None,
    limit: int | None = None,
    scenario: Scenario | None = None,
) -> Iterator[Upload]:
    """The patrol's frames rendered and encoded, not yet posted: a benchmark renders them
    all first, so that the simulator does not take the cores the service runs on (an
    office frame at 640x480 holds about 1.4 MB: its two PNGs and its object-id image)."""
    map_id = map_id or world.name
    scenario = scenario or build_scenario(world)
    for n, frame in enumerate(render_patrol(world, camera=camera, scenario=scenario)):
        if limit is not None and n >= limit:
            return
        yield upload(frame, map_id)


def post_upload(client: Client, item: Upload) -> FrameAccepted:
    return client.post_frame(item.meta, item.color_png, item.depth_png)


def patrol(
    world: World,
    client: Client,
    *,
    map_id: str | None = None,
    camera: CameraSpec | None = None,
    rate_hz: float | None = None,
    limit: int | None = None,
    scenario: Scenario | None = None,
    on_frame: Callable[[SimFrame, FrameAccepted], None] | None = None,
    robot_id: str = "sim",
) -> Iterator[tuple[SimFrame, FrameAccepted]]:
    """Render and POST the patrol (at ``rate_hz`` if given); yields what was posted."""
    map_id = map_id or world.name
    scenario = scenario or build_scenario(world)
    interval = 1.0 / rate_hz if rate_hz else 0.0
    next_at = time.monotonic()
    for n, frame in enumerate(render_patrol(world, camera=camera, scenario=scenario)):
        if limit is not None and n >= limit:
            return
        if interval:
            time.sleep(max(0.0, next_at - time.monotonic()))
            next_at += interval
        accepted = client.post_frame(*encoded(frame, map_id, robot_id))
        if on_frame:
            on_frame(frame, accepted)
        yield frame, accepted
