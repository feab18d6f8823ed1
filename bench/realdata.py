"""``objectworld bench kitchen DIR``: the real static kitchen sequence, where every object
must come out as one instance (the labelled mOSD scenes are in ``bench.mosd``)."""

from __future__ import annotations

import itertools
import math
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from api.client import Client
from bench.runner import running_service
from models.world import MapSettings
from sim.importer import import_tum
from sim.registration import SEVEN_SCENES_KINECT
from sim.tum import read_camera, read_sequence

#: The kitchen sequence's floor, about 1.5 m below the table's camera (see its README).
KITCHEN_FLOOR_Z_M = -1.5
#: A static object's sightings farther apart than this mean it was split or mis-associated.
SPREAD_LIMIT_M = 0.10


@contextmanager
def service(url: str | None, api_key: str | None, workers: int) -> Iterator[tuple[str, str]]:
    if url:
        if not api_key:
            raise SystemExit("--url needs --api-key (an admin key)")
        yield url, api_key
        return
    with running_service(workers=workers) as running:
        yield running.url, running.admin_key


def _largest_distance(points: list[tuple[float, float, float]]) -> float:
    """Largest distance between two sightings of one instance."""
    return max((math.dist(a, b) for a, b in itertools.combinations(points, 2)), default=0.0)


def run_kitchen(directory: Path, *, url: str | None = None, api_key: str | None = None,
                workers: int = 2, floor_z_m: float = KITCHEN_FLOOR_Z_M,
                crops: Path | None = None, limit: int | None = None,
                show_progress: bool = True, register: bool = True) -> dict[str, Any]:  # fmt: skip
    """POST the static kitchen sequence; report planes, segments, instances and how many
    instances have sightings farther apart than SPREAD_LIMIT_M. With ``register`` (and a
    camera.json saying the depth is not registered, as 7-Scenes') the depth is re-projected
    into the colour camera first (``sim.registration.SEVEN_SCENES_KINECT``)."""
    camera = read_camera(Path(directory))  # fail early on a wrong directory
    calibration = SEVEN_SCENES_KINECT if register and not camera.depth_registered else None
    total = sum(1 for _ in read_sequence(Path(directory)))
    with service(url, api_key, workers) as (base, admin_key), Client(base, admin_key) as admin:
        map_id = f"kitchen-{int(time.time())}"
        admin.put_map_settings(map_id, MapSettings(floor_z_m=floor_z_m, keyframes="all"))
        robot = Client(base, admin.create_key("robot", name="bench-kitchen").api_key)
        bar = tqdm(total=min(total, limit or total), desc="post", unit="frame",
                   disable=not show_progress)  # fmt: skip
        start = time.monotonic()
        accepted = import_tum(Path(directory), robot, robot_id="kinect", map_id=map_id,
                              limit=limit, progress=bar.update,
                              depth_to_color=calibration)  # fmt: skip
        bar.close()
        robot.close()
        jobs = admin.wait_for_jobs([a.job_id for a in accepted if a.job_id], timeout_s=3600)
        admin.wait_idle(timeout_s=3600)  # the backtrack jobs the frames queued
        elapsed = time.monotonic() - start
        false_alarms = _false_alarms(admin, map_id, [a.frame_id for a in accepted])
        planes = admin.list_planes(map_id)
        per_frame = [len(admin.get_frame_segments(a.frame_id)) for a in accepted]
        instances = admin.list_instances(map_id=map_id)
        rows: list[dict[str, Any]] = []
        for inst in instances:
            sightings = admin.instance_history(inst.instance_id)
            points = [(s.position.x, s.position.y, s.position.z) for s in sightings]
            segments = [admin.get_segment(s.segment_id) for s in sightings]
            widths = [seg.dims.width for seg in segments]
            centroids = [(seg.centroid.x, seg.centroid.y, seg.centroid.z) for seg in segments]
            rows.append({
                "instance_id": inst.instance_id, "class_id": inst.class_id,
                "sightings": len(sightings), "position": list(np.mean(points, axis=0).round(3)),
                "spread_m": round(_largest_distance(points), 3),
                "centroid_spread_m": round(_largest_distance(centroids), 3),
                "width_m": round(max(widths, default=0.0), 3),
                "exemplar": sightings[len(sightings) // 2].segment_id if sightings else None,
            })  # fmt: skip
        if crops is not None:
            crops.mkdir(parents=True, exist_ok=True)
            for row in sorted(rows, key=lambda r: -r["sightings"])[:12]:
                if row["exemplar"]:
                    data = admin.get_segment_crop(row["exemplar"])
                    (crops / f"instance_{row['instance_id']:03d}.png").write_bytes(data)
        summaries = [admin.get_frame(a.frame_id).summary for a in accepted]
    return {
        "frames": len(accepted),
        "depth_registered": calibration is not None,
        "failed_jobs": sum(j.state.value != "done" for j in jobs),
        "planes": [
            {
                "plane_id": p.plane_id,
                "height": round(p.height, 3),
                "area": round(p.area, 2),
                "is_floor": p.is_floor,
                "observations": p.observations,
            }
            for p in planes
        ],  # fmt: skip
        "segments_per_frame": {
            "mean": float(np.mean(per_frame)) if per_frame else 0.0,
            "min": min(per_frame, default=0),
            "max": max(per_frame, default=0),
        },  # fmt: skip
        "instances": rows,
        "classes": len({r["class_id"] for r in rows}),
        "instances_spread_over_limit": sum(r["spread_m"] > SPREAD_LIMIT_M for r in rows),
        # a diagnostic: the same with each sighting at its segment's centroid (the surface
        # one view saw) instead of the fused position (worker.association.fused_position)
        "instances_centroids_over_limit": sum(
            r["centroid_spread_m"] > SPREAD_LIMIT_M for r in rows
        ),
        # a diagnostic, not the target: partial views of a large object (a 35 cm magazine
        # stack cut by the image border) move its sightings' centroids by up to its size
        "instances_spread_beyond_width": sum(
            r["spread_m"] > SPREAD_LIMIT_M + r["width_m"] for r in rows
        ),
        "multi_sighting_instances": sum(r["sightings"] > 1 for r in rows),
        "icp_runs": sum(s.icp_runs for s in summaries if s),
        "icp_cache_hits": sum(s.icp_cache_hits for s in summaries if s),
        "frames_per_s": len(accepted) / elapsed if elapsed else 0.0,
        "false_alarms": false_alarms,
    }


def _false_alarms(admin: Client, map_id: str, frame_ids: list[str]) -> dict[str, int]:
    """Nothing moves in the kitchen: every disappearance or appearance reported is false.
    The sequence is split into two sessions at its middle frame's stamp (issue 26); counted
    are the feature map's events over the whole sequence and the changes of the second
    session by each method."""
    stamps = sorted(admin.get_frame(f).stamp for f in frame_ids)
    if not stamps:
        return {}
    middle = stamps[len(stamps) // 2].isoformat()
    out = {
        "feature_events": admin.feature_events(map_id, start=stamps[0].isoformat()).count,
    }
    for method in ("graph", "disappearance", "fused"):
        found = admin.changes(map_id, start=middle, method=method).data
        out[f"changes_{method}"] = len(found)
    return out


def format_kitchen(r: dict[str, Any]) -> str:
    lines = [
        f"kitchen benchmark: {r['frames']} frames ({r['failed_jobs']} failed), "
        f"{r['frames_per_s']:.2f} frames/s end to end, depth "
        + ("re-projected into the colour camera" if r["depth_registered"] else "as recorded"),
        "planes: "
        + "; ".join(
            f"{p['plane_id']} at {p['height']:.2f} m, {p['area']:.2f} m2"
            + (" (floor)" if p["is_floor"] else "")
            for p in r["planes"]
        ),
        f"segments per frame: mean {r['segments_per_frame']['mean']:.1f}, "
        f"min {r['segments_per_frame']['min']}, max {r['segments_per_frame']['max']}",
        f"instances: {len(r['instances'])} ({r['multi_sighting_instances']} seen more than "
        f"once) in {r['classes']} classes; with sightings > {SPREAD_LIMIT_M * 100:.0f} cm "
        f"apart: {r['instances_spread_over_limit']}",
        f"  (diagnostic) farther apart than {SPREAD_LIMIT_M * 100:.0f} cm plus the instance's "
        f"widest view: {r['instances_spread_beyond_width']}; with the segments' centroids "
        f"instead of the sightings' fused positions: {r['instances_centroids_over_limit']}",
        f"ICP runs {r['icp_runs']}, cache hits {r['icp_cache_hits']}",
        "false alarms (nothing moves): feature-map events "
        f"{r['false_alarms'].get('feature_events', 0)}; changes in the second half by "
        "graph / disappearance / fused: "
        + " / ".join(str(r["false_alarms"].get(f"changes_{m}", 0))
                     for m in ("graph", "disappearance", "fused")),  # fmt: skip
        f"  {'instance':>8s} {'class':>5s} {'sightings':>9s} {'spread m':>8s} {'centroids':>9s}"
        f" {'width m':>7s}  position (m)",
    ]
    for row in sorted(r["instances"], key=lambda x: -x["sightings"]):
        x, y, z = row["position"]
        lines.append(f"  {row['instance_id']:8d} {row['class_id'] or 0:5d} {row['sightings']:9d} "
                     f"{row['spread_m']:8.3f} {row['centroid_spread_m']:9.3f} "
                     f"{row['width_m']:7.3f}  "
                     f"({x:.2f}, {y:.2f}, {z:.2f})")  # fmt: skip
    return "\n".join(lines)
