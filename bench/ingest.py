"""Ingest load benchmark (``make bench-ingest``): 4 concurrent clients POST 640x480 frames
(PNG colour ~0.5 MB, 16-bit PNG depth) for 30 s against ``objectworld up`` on the embedded
database. Prints accepted frames/s, p50/p95 request latency and API memory."""

from __future__ import annotations

import argparse
import json
import statistics
import threading
import time
from datetime import UTC, datetime
from typing import Any

import cv2
import numpy as np

from api.client import ApiError, Client
from bench.runner import rss_mb, running_service
from models.images import encode_color_png, encode_depth_png
from models.world import MapSettings

WIDTH, HEIGHT = 640, 480


def textured_frame(seed: int) -> tuple[bytes, bytes]:
    """A Kinect-sized frame whose PNGs have realistic sizes (smooth scene + sensor noise)."""
    rng = np.random.default_rng(seed)
    v, u = np.mgrid[0:HEIGHT, 0:WIDTH].astype(np.float32)
    base = np.stack([u / WIDTH * 200, v / HEIGHT * 200, (u + v) / (WIDTH + HEIGHT) * 255], -1)
    blobs = cv2.GaussianBlur(rng.uniform(0, 255, (HEIGHT, WIDTH, 3)).astype(np.float32), (0, 0), 9)
    noise = rng.normal(0, 6, (HEIGHT, WIDTH, 3))
    color = np.clip(0.6 * base + 0.4 * blobs * 3 - 150 + noise, 0, 255).astype(np.uint8)
    depth = 1500 + 600 * (v / HEIGHT) + rng.normal(0, 3, (HEIGHT, WIDTH))
    depth[rng.random((HEIGHT, WIDTH)) < 0.03] = 0
    return encode_color_png(color), encode_depth_png(depth.astype(np.uint16))


def meta(frame_id: str) -> dict[str, object]:
    return {
        "robot_id": "bench",
        "map_id": "bench",
        "frame_id": frame_id,
        "stamp": datetime.now(UTC).isoformat(),
        "intrinsics": {
            "fx": 525.0,
            "fy": 525.0,
            "cx": 319.5,
            "cy": 239.5,
            "width": WIDTH,
            "height": HEIGHT,
        },
        "depth_scale": 1000.0,
        "pose": {
            "position": {"x": 0.0, "y": 0.0, "z": 1.2},
            "orientation": {"x": -0.5, "y": 0.5, "z": -0.5, "w": 0.5},
        },
    }


def run(
    duration_s: float, clients: int, workers: int, keyframes: str = "all"
) -> dict[str, Any]:
    """``keyframes``: the map's setting. ``all`` (default) queues every frame for the
    workers, as before keyframes; with ``auto`` the frames, all from one pose, are skipped
    at ingest after the first, and the workers have little to do."""
    frames = [textured_frame(seed) for seed in range(8)]
    sizes = [len(c) for c, _ in frames]
    with running_service(workers=workers) as service:
        api_pid = service.child_pids("-m cli api")[0]
        mem_start = rss_mb(api_pid)
        with Client(service.url, service.admin_key) as admin:
            robot_key = admin.create_key("robot", name="bench").api_key
            admin.put_map_settings("bench", MapSettings(keyframes=keyframes))
        latencies: list[float] = []
        rejected = [0]
        lock = threading.Lock()
        stop_at = time.monotonic() + duration_s

        def client_loop(index: int) -> None:
            with Client(service.url, robot_key, max_429_retries=0) as client:
                n = 0
                while time.monotonic() < stop_at:
                    color, depth = frames[(index + n) % len(frames)]
                    start = time.perf_counter()
                    try:
                        client.post_frame(meta(f"c{index}_{n:06d}"), color, depth)
                        with lock:
                            latencies.append(time.perf_counter() - start)
                    except ApiError as exc:
                        if exc.status != 429:
                            raise
                        with lock:
                            rejected[0] += 1
                    n += 1

        threads = [threading.Thread(target=client_loop, args=(i,)) for i in range(clients)]
        started = time.monotonic()
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        elapsed = time.monotonic() - started
        mem_end = rss_mb(api_pid)
    lat = sorted(latencies)
    return {
        "clients": clients,
        "workers": workers,
        "keyframes": keyframes,
        "duration_s": round(elapsed, 1),
        "color_png_kb": round(statistics.mean(sizes) / 1024, 1),
        "depth_png_kb": round(statistics.mean(len(d) for _, d in frames) / 1024, 1),
        "accepted": len(lat),
        "rejected_429": rejected[0],
        "accepted_fps": round(len(lat) / elapsed, 1),
        "p50_ms": round(1000 * lat[len(lat) // 2], 1) if lat else 0.0,
        "p95_ms": round(1000 * lat[int(len(lat) * 0.95)], 1) if lat else 0.0,
        "api_rss_start_mb": round(mem_start, 1),
        "api_rss_end_mb": round(mem_end, 1),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--duration-s", type=float, default=30.0)
    parser.add_argument("--clients", type=int, default=4)
    parser.add_argument("--workers", type=int, default=2, help="worker processes of the service")
    parser.add_argument("--keyframes", choices=["all", "auto"], default="all",
                        help="the map's setting (all: every frame queued)")  # fmt: skip
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    result = run(args.duration_s, args.clients, args.workers, args.keyframes)
    if args.json:
        print(json.dumps(result))
        return
    print(
        f"ingest benchmark: {result['clients']} clients x {result['duration_s']} s, "
        f"{result['workers']} workers, keyframes {result['keyframes']}, "
        f"colour PNG {result['color_png_kb']} KB, "
        f"depth PNG {result['depth_png_kb']} KB"
    )
    print(
        f"  accepted      {result['accepted']} frames ({result['accepted_fps']} frames/s), "
        f"{result['rejected_429']} answered 429"
    )
    print(f"  latency       p50 {result['p50_ms']} ms, p95 {result['p95_ms']} ms")
    print(
        f"  API memory    {result['api_rss_start_mb']} MiB at start, "
        f"{result['api_rss_end_mb']} MiB at end"
    )


if __name__ == "__main__":
    main()
