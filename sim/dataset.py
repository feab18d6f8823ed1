"""``objectworld sim render``: a simulated patrol written as a TUM RGB-D dataset plus ground
truth (per-pixel object ids, placements per session, changes between sessions)."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from sim.patrol import SimFrame, render_patrol, session_start
from sim.scenario import Scenario, build_scenario
from sim.tum import pose_line
from sim.world import CameraSpec, World

DEPTH_SCALE = 1000.0


def ground_truth(world: World, scenario: Scenario) -> dict[str, Any]:
    """World-level ground truth shared by the dataset and the live benchmark."""
    return {
        "world": world.name,
        "seed": world.seed,
        "sessions": [
            {"index": k, "start": session_start(world, k).isoformat()}
            for k in range(world.sessions)
        ],
        "classes": [
            {"index": i, "name": c.name, "shape": c.shape, "size": list(c.size)}
            for i, c in enumerate(world.classes)
        ],
        "objects": [
            {"object_id": o.object_id, "class_index": o.class_index, "class": o.class_name}
            for o in scenario.objects
        ],
        "placements": [
            {
                "session": k,
                "object_id": oid,
                "instance_id": p.instance_id,
                "surface": p.surface,
                "x": p.x,
                "y": p.y,
                "z": p.z,
                "yaw_deg": p.yaw_deg,
            }
            for k, session in enumerate(scenario.sessions)
            for oid, p in sorted(session.items())
        ],
        "changes": [
            {"from_session": k, "to_session": k + 1, **change}
            for k, change in enumerate(scenario.changes)
        ],
    }


def frame_record(frame: SimFrame) -> dict[str, Any]:
    ids, counts = np.unique(frame.rendered.object_ids, return_counts=True)
    return {
        "frame_id": frame.view.frame_id,
        "stamp": frame.view.stamp.timestamp(),
        "session": frame.view.session,
        "surface": frame.view.surface,
        "objects": {str(int(i)): int(c) for i, c in zip(ids, counts, strict=True) if i},
    }


def write_dataset(
    world: World,
    out: Path,
    *,
    camera: CameraSpec | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> dict[str, Any]:
    """Render every view to ``out``; returns the ground truth written to ``world.json``."""
    out = Path(out)
    for sub in ("rgb", "depth", "gt"):
        (out / sub).mkdir(parents=True, exist_ok=True)
    scenario = build_scenario(world)
    camera = camera or world.camera
    gt = ground_truth(world, scenario)
    frames = []
    rgb_lines, depth_lines = ["# timestamp filename"], ["# timestamp filename"]
    true_lines = ["# timestamp tx ty tz qx qy qz qw (true map <- camera optical frame)"]
    loc_lines = ["# timestamp tx ty tz qx qy qz qw (as reported by localization)"]
    from sim.patrol import plan_views

    total = len(plan_views(world))
    for n, frame in enumerate(render_patrol(world, camera=camera, scenario=scenario), 1):
        stamp = frame.view.stamp.timestamp()
        name = f"{stamp:.6f}"
        cv2.imwrite(
            str(out / "rgb" / f"{name}.png"), cv2.cvtColor(frame.rendered.color, cv2.COLOR_RGB2BGR)
        )
        cv2.imwrite(str(out / "depth" / f"{name}.png"), frame.rendered.depth_mm)
        cv2.imwrite(str(out / "gt" / f"{name}.png"), frame.rendered.object_ids)
        rgb_lines.append(f"{name} rgb/{name}.png")
        depth_lines.append(f"{name} depth/{name}.png")
        true_lines.append(pose_line(stamp, frame.view.true_pose))
        loc_lines.append(pose_line(stamp, frame.view.reported_pose))
        frames.append(frame_record(frame))
        if progress:
            progress(n, total)
    (out / "rgb.txt").write_text("\n".join(rgb_lines) + "\n")
    (out / "depth.txt").write_text("\n".join(depth_lines) + "\n")
    (out / "groundtruth.txt").write_text("\n".join(true_lines) + "\n")
    (out / "localization.txt").write_text("\n".join(loc_lines) + "\n")
    (out / "camera.json").write_text(
        json.dumps(
            {
                "fx": camera.fx,
                "fy": camera.fy,
                "cx": camera.cx,
                "cy": camera.cy,
                "width": camera.width,
                "height": camera.height,
                "depth_scale": DEPTH_SCALE,
                "map_id": world.name,
            },
            indent=1,
        )
    )
    gt["frames"] = frames
    (out / "world.json").write_text(json.dumps(gt, indent=1))
    return gt
