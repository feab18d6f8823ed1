"""``objectworld demo``: run the service on a fresh embedded database, post frames through
the HTTP API with the Python client, wait for processing, print what the service reports."""

from __future__ import annotations

import os
import secrets
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

from service.client import Client
from service.embedded import free_port
from service.images import encode_color_png, encode_depth_png
from service.settings import Settings

WIDTH, HEIGHT, FOCAL = 640, 480, 525.0


def synthetic_frame(index: int) -> tuple[np.ndarray, np.ndarray]:
    """A wall 2 m away with a box 1.5 m away, shifted a little per frame (colour, depth mm)."""
    v, u = np.mgrid[0:HEIGHT, 0:WIDTH]
    depth = np.full((HEIGHT, WIDTH), 2000, dtype=np.uint16)
    u0 = 200 + 20 * index
    box = (u >= u0) & (u < u0 + 160) & (v >= 160) & (v < 320)
    depth[box] = 1500
    color = np.zeros((HEIGHT, WIDTH, 3), dtype=np.uint8)
    color[..., 0] = (u * 255 // WIDTH).astype(np.uint8)
    color[..., 1] = (v * 255 // HEIGHT).astype(np.uint8)
    color[..., 2] = 90
    color[box] = (200, 40, 40)
    return color, depth


def run_demo(settings: Settings, *, keep_data: bool = False, port: int = 0, frames: int = 5) -> int:
    data_dir = Path(tempfile.mkdtemp(prefix="objectworld-demo-"))
    port = port or free_port()
    admin_key = secrets.token_urlsafe(24)
    env = dict(os.environ, OBJECTWORLD_ADMIN_KEY=admin_key, OBJECTWORLD_MONGODB_URI="")
    cmd = [
        sys.executable,
        "-m",
        "service",
        "--data-dir",
        str(data_dir),
        "up",
        "--port",
        str(port),
        "--workers",
        "2",
    ]
    print(f"starting: objectworld up (data in {data_dir}, port {port})", flush=True)
    service = subprocess.Popen(cmd, env=env)
    url = f"http://127.0.0.1:{port}"
    try:
        with Client(url, admin_key) as admin:
            admin.wait_ready(timeout_s=120)
            robot_key = admin.create_key("robot", name="demo robot").api_key
            with Client(url, robot_key) as robot:
                accepted = []
                for i in range(frames):
                    color, depth = synthetic_frame(i)
                    meta = {
                        "robot_id": "demo-robot",
                        "map_id": "demo",
                        "frame_id": f"demo_{i:03d}",
                        "stamp": datetime.now(UTC).isoformat(),
                        "intrinsics": {
                            "fx": FOCAL,
                            "fy": FOCAL,
                            "cx": 319.5,
                            "cy": 239.5,
                            "width": WIDTH,
                            "height": HEIGHT,
                        },
                        "depth_scale": 1000.0,
                        "pose": {
                            "position": {"x": 0.1 * i, "y": 0.0, "z": 1.2},
                            "orientation": {"x": -0.5, "y": 0.5, "z": -0.5, "w": 0.5},
                        },
                    }
                    accepted.append(
                        robot.post_frame(meta, encode_color_png(color), encode_depth_png(depth))
                    )
                    print(f"posted {accepted[-1].frame_id} -> job {accepted[-1].job_id}")
            start = time.monotonic()
            jobs = admin.wait_for_jobs([a.job_id for a in accepted], timeout_s=120)
            print(f"all {len(jobs)} jobs finished in {time.monotonic() - start:.1f} s")
            print(f"{'frame':10s} {'state':10s} {'points':>7s}  map-frame bounding box (m)")
            for a in accepted:
                frame = admin.get_frame(a.frame_id)
                s = frame.summary
                box = (
                    f"({s.bbox_min.x:.2f}, {s.bbox_min.y:.2f}, {s.bbox_min.z:.2f}) .. "
                    f"({s.bbox_max.x:.2f}, {s.bbox_max.y:.2f}, {s.bbox_max.z:.2f})"
                    if s and s.bbox_min and s.bbox_max
                    else "-"
                )
                print(
                    f"{frame.frame_id:10s} {frame.state.value:10s} "
                    f"{s.point_count if s else 0:7d}  {box}"
                )
            counts = admin.job_counts()
            print("jobs by state:", ", ".join(f"{k}={v}" for k, v in sorted(counts.items())))
        return 0
    finally:
        service.send_signal(signal.SIGTERM)
        try:
            service.wait(60)
        except subprocess.TimeoutExpired:
            service.kill()
        print(f"service stopped (exit {service.returncode})")
        if keep_data:
            print(f"data kept in {data_dir}")
        else:
            shutil.rmtree(data_dir, ignore_errors=True)
