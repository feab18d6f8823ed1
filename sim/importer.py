"""``objectworld import tum``: POST a TUM RGB-D sequence through the HTTP API, and read the
mOSD labelled scenes."""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from api.client import Client
from models.frames import FrameAccepted
from models.images import encode_depth_png, read_depth_png
from sim.registration import DepthToColor, color_pose, register_depth
from sim.tum import Camera, SequenceError, read_camera, read_sequence
from worker.clustering.graph import components
from worker.geometry import matrix_to_quaternion


def pose_dict(pose: np.ndarray) -> dict[str, dict[str, float]]:
    q = matrix_to_quaternion(pose[:3, :3])
    t = pose[:3, 3]
    return {
        "position": {"x": float(t[0]), "y": float(t[1]), "z": float(t[2])},
        "orientation": {"x": float(q[0]), "y": float(q[1]), "z": float(q[2]), "w": float(q[3])},
    }


def frame_meta(
    *, robot_id: str, map_id: str, frame_id: str, stamp: float, camera: Camera, pose: np.ndarray
) -> dict[str, Any]:
    return {
        "robot_id": robot_id,
        "map_id": map_id,
        "frame_id": frame_id,
        "stamp": stamp,
        "intrinsics": camera.intrinsics(),
        "depth_scale": camera.depth_scale,
        "pose": pose_dict(pose),
    }


def import_tum(
    directory: Path,
    client: Client,
    *,
    robot_id: str,
    map_id: str,
    intrinsics: str | None = None,
    depth_scale: float | None = None,
    limit: int | None = None,
    rate_hz: float | None = None,
    progress: Callable[[int], None] | None = None,
    depth_to_color: DepthToColor | None = None,
) -> list[FrameAccepted]:
    """POST every associated frame; frame ids are ``<map>_<stamp>`` so a re-run is idempotent.

    ``depth_to_color``: re-project each depth image into the colour camera first and post
    the colour camera's intrinsics and pose (``sim.registration``), for a sequence whose
    depth is not registered to its colour; refused for one whose camera.json says it is."""
    camera = read_camera(Path(directory), intrinsics=intrinsics, depth_scale=depth_scale)
    if depth_to_color is not None and camera.depth_registered:
        raise SequenceError(f"{directory}: camera.json says its depth is registered to colour")
    posted = camera
    if depth_to_color is not None:
        c = depth_to_color
        posted = replace(camera, fx=c.fx, fy=c.fy, cx=c.cx, cy=c.cy, depth_registered=True)
    accepted = []
    interval = 1.0 / rate_hz if rate_hz else 0.0
    next_at = time.monotonic()
    for n, frame in enumerate(read_sequence(Path(directory))):
        if limit is not None and n >= limit:
            break
        if interval:
            time.sleep(max(0.0, next_at - time.monotonic()))
            next_at += interval
        meta = frame_meta(
            robot_id=robot_id,
            map_id=map_id,
            frame_id=f"{map_id}_{frame.stamp:.6f}",
            stamp=frame.stamp,
            camera=posted,
            pose=frame.pose if depth_to_color is None else color_pose(frame.pose, depth_to_color),
        )
        depth = frame.depth.read_bytes()
        if depth_to_color is not None:
            try:
                raw = read_depth_png(depth)
            except ValueError as exc:
                raise SequenceError(f"{frame.depth}: {exc}") from exc
            intr = (camera.fx, camera.fy, camera.cx, camera.cy)
            depth = encode_depth_png(register_depth(raw, intr, camera.depth_scale, depth_to_color))
        accepted.append(client.post_frame(meta, frame.rgb.read_bytes(), depth))
        if progress:
            progress(1)
    return accepted


@dataclass(frozen=True)
class LabelledScene:
    """One mOSD scene: images as stored, the label image and the frame meta."""

    name: str
    color: bytes
    depth: bytes
    labels: np.ndarray  # (H, W) uint16: 0 no depth, 1-9 table, >= 20 object parts
    meta: dict[str, Any]

    def part_masks(self) -> dict[int, np.ndarray]:
        """Each label >= 20 on its own, as stored."""
        return {int(v): self.labels == v for v in np.unique(self.labels) if v >= 20}

    def object_masks(self, *, join_hidden: bool = False) -> dict[int, np.ndarray]:
        """The objects of the scene, keyed by their lowest label.

        The learn scenes label surface parts, not objects: labels with the same tens digit
        are parts of one object (a mug's body 30 and rim 31, a bowl's outside 40 and inside
        41, a pot's body and handles 50-53; seen in the label images of learn33-41). Parts
        that touch in the image (within 3 px) are one object. Parts kept apart by an
        occluder (learn18, learn27-32: a box behind another box, seen on both sides of
        it) are separate visible pieces, since no segmentation into connected regions can
        join them, unless ``join_hidden``."""
        parts = self.part_masks()
        labels = sorted(parts)
        near = np.ones((7, 7), np.uint8)
        pairs = []
        for i, a in enumerate(labels):
            grown = cv2.dilate(parts[a].astype(np.uint8), near) > 0
            for j in range(i + 1, len(labels)):
                b = labels[j]
                if a // 10 == b // 10 and (join_hidden or bool((grown & parts[b]).any())):
                    pairs.append((i, j))
        objects: dict[int, np.ndarray] = {}
        first: dict[int, int] = {}  # component -> its lowest label (labels are sorted)
        for label, comp in zip(labels, components(len(labels), np.array(pairs)), strict=True):
            key = first.setdefault(int(comp), label)
            objects[key] = objects[key] | parts[label] if key in objects else parts[label]
        return objects


def read_mosd(directory: Path) -> Iterator[LabelledScene]:
    """Scenes ``learnN`` (or any ``NAME.color.png`` with depth, label and json) in order."""
    directory = Path(directory)
    names = sorted(
        (p.name[: -len(".color.png")] for p in directory.glob("*.color.png")),
        key=lambda s: (len(s), s),
    )
    if not names:
        raise FileNotFoundError(f"{directory} has no *.color.png scenes")
    for name in names:
        info = json.loads((directory / f"{name}.json").read_text())
        labels = cv2.imread(str(directory / f"{name}.label.png"), cv2.IMREAD_UNCHANGED)
        if labels is None:
            raise FileNotFoundError(f"{directory / name}.label.png is missing or unreadable")
        meta = {
            "intrinsics": info["intrinsics"],
            "depth_scale": float(info.get("depth_scale", 1000.0)),
            "pose": info["pose"],
        }
        yield LabelledScene(
            name,
            (directory / f"{name}.color.png").read_bytes(),
            (directory / f"{name}.depth.png").read_bytes(),
            labels,
            meta,
        )
