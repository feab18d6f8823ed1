"""``objectworld bench stream WORLD --fps 30 --seconds S``: a simulated robot streams what
its camera sees at camera rate into a running service (issue 23), and the benchmark
prints what a live deployment needs to know: accepted frames/s, 429s, queue depth over
time, keyframes processed and skipped, lag from POST to processed, disk growth, and the
discovery scores beside those of processing each view once.

The robot stands at each view of the world's patrol for ``--dwell`` seconds, its camera
sending the view at ``--fps``, then goes on to the next view. Simplification: it jumps
between views (no poses interpolated, so no frames rendered on the way), and the frames
of one stay are one rendering sent again (the same sensor noise), so each stay gives one
keyframe and the rest is skipped. The views are rendered once and kept on disk
(``--cache``) so that rendering does not limit the stream. The service keeps skipped
frames' images ``--skipped-ttl`` seconds (30; its default is an hour) so that the growth
over the stream's last minute is the growth after the TTL."""

from __future__ import annotations

import argparse
import hashlib
import json
import pickle
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pymongo

from api.client import ApiError, Client
from bench.discovery import score_map
from bench.runner import RunningService, running_service
from models.clock import from_ts
from service.embedded import discover
from service.store.blobs import BlobStore
from service.store.usage import collection_bytes
from sim.robot import Upload, render_uploads
from sim.scenario import build_scenario
from sim.world import load_world

CACHE = Path.home() / ".cache" / "objectworld" / "renders"


@dataclass(frozen=True)
class Sent:
    frame_id: str
    view: int


def rendered_views(world_name: str, views: int, cache: Path) -> list[Upload]:
    """The first ``views`` frames of the world's patrol, rendered or read from ``cache``."""
    world = load_world(world_name)
    key = hashlib.sha256(f"{world_name}:{views}:{world.camera}".encode()).hexdigest()[:12]
    path = cache / f"{world_name}-{views}-{key}.pkl"
    if path.is_file():
        with path.open("rb") as fh:
            return list(pickle.load(fh))
    uploads = list(render_uploads(world, limit=views))
    cache.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    with tmp.open("wb") as fh:
        pickle.dump(uploads, fh)
    tmp.replace(path)
    return uploads


def disk_bytes(data_dir: Path) -> int:
    """Bytes of the service's data dir (the embedded database's files)."""
    return sum(p.stat().st_size for p in data_dir.rglob("*") if p.is_file())


def stored_bytes(db: Any, data_dir: Path) -> int:
    """Data bytes of every collection (what the database holds, freed space not counted)
    and of the blob files beside it (``up`` keeps images in ``<data_dir>/blobs``)."""
    files = BlobStore(db, data_dir / "blobs").files_usage() or {"bytes": 0}
    return sum(u["bytes"] for u in collection_bytes(db).values()) + files["bytes"]


def stream(
    service: RunningService,
    uploads: list[Upload],
    *,
    map_id: str,
    fps: float,
    seconds: float,
    dwell_s: float,
    posters: int = 4,
) -> dict[str, Any]:
    """Post the stream in real time; returns what was sent, refused and seen meanwhile."""
    with Client(service.url, service.admin_key) as admin:
        robot_key = admin.create_key("robot", name="bench-stream").api_key
    total = int(fps * seconds)
    per_view = max(int(fps * dwell_s), 1)
    sent: list[Sent] = []
    refused: list[float] = []
    latencies: list[float] = []
    lock = threading.Lock()
    start = time.monotonic()
    next_index = [0]

    def poster() -> None:
        with Client(service.url, robot_key, max_429_retries=0) as robot:
            while True:
                with lock:
                    n = next_index[0]
                    next_index[0] += 1
                if n >= total:
                    return
                due = start + n / fps
                if (wait := due - time.monotonic()) > 0:
                    time.sleep(wait)
                view = min(n // per_view, len(uploads) - 1)
                item = uploads[view]
                stamp = from_ts(float(time.time()))
                meta = {**item.meta, "frame_id": f"{map_id}-{n:06d}", "stamp": stamp.isoformat()}
                began = time.perf_counter()
                try:
                    robot.post_frame(meta, item.color_png, item.depth_png)
                except ApiError as exc:
                    if exc.status != 429:
                        raise
                    with lock:
                        refused.append(time.monotonic() - start)
                    continue
                with lock:
                    latencies.append(time.perf_counter() - began)
                    sent.append(Sent(str(meta["frame_id"]), view))

    depth: list[tuple[float, int]] = []
    disk: list[tuple[float, int, int]] = []  # (t, data dir bytes, stored bytes)
    done = threading.Event()
    uri = discover(service.data_dir)
    assert uri is not None

    def monitor() -> None:
        db: Any = pymongo.MongoClient(uri)["objectworld"]
        with Client(service.url, service.admin_key) as admin:
            while not done.wait(1.0):
                counts = admin.job_counts()
                t = time.monotonic() - start
                depth.append((t, counts.get("queued", 0)))
                disk.append((t, disk_bytes(service.data_dir), stored_bytes(db, service.data_dir)))

    watcher = threading.Thread(target=monitor, daemon=True)
    watcher.start()
    threads = [threading.Thread(target=poster) for _ in range(posters)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    streamed_s = time.monotonic() - start
    with Client(service.url, service.admin_key) as admin:
        admin.wait_idle(timeout_s=1800)
    drained_s = time.monotonic() - start
    done.set()
    watcher.join()
    return {
        "sent": sent,
        "refused": refused,
        "latencies": latencies,
        "depth": depth,
        "disk": disk,
        "streamed_s": streamed_s,
        "drained_s": drained_s,
    }


def _pct(values: list[float], q: float) -> float:
    ordered = sorted(values)
    return ordered[min(int(q * len(ordered)), len(ordered) - 1)] if ordered else 0.0


def run(
    world_name: str,
    *,
    fps: float,
    seconds: float,
    dwell_s: float,
    workers: int,
    cache: Path,
    skipped_ttl_s: float,
) -> dict[str, Any]:
    world = load_world(world_name)
    views = min(int(seconds / dwell_s) + 1, 10**6)
    uploads = rendered_views(world_name, views, cache)
    scenario = build_scenario(world)
    retention = {
        "OBJECTWORLD_SKIPPED_IMAGES_TTL_S": str(skipped_ttl_s),
        "OBJECTWORLD_COMPACT_INTERVAL_S": str(max(min(skipped_ttl_s / 3, 300.0), 5.0)),
    }
    with running_service(workers=workers, extra_env=retention) as service:
        disk_start = disk_bytes(service.data_dir)
        got = stream(service, uploads, map_id=world.name, fps=fps, seconds=seconds, dwell_s=dwell_s)
        with Client(service.url, service.admin_key) as admin:
            frames = {s.frame_id: admin.get_frame(s.frame_id) for s in got["sent"]}
            keyframes = {fid: f for fid, f in frames.items() if f.state.value == "processed"}
            truths = {
                s.frame_id: uploads[s.view].truth for s in got["sent"] if s.frame_id in keyframes
            }
            _, scores = score_map(admin, world, scenario, world.name, truths, world.camera)
    lag = [
        (f.processed_at - f.received_at).total_seconds()
        for f in keyframes.values()
        if f.processed_at
    ]
    decided = [
        (f.processed_at - f.received_at).total_seconds() for f in frames.values() if f.processed_at
    ]
    depth = got["depth"]
    last_minute = [q for t, q in depth if t >= got["streamed_s"] - 60 and t <= got["streamed_s"]]
    disk = [d for d in got["disk"] if d[0] <= got["streamed_s"]]
    late = [d for d in disk if d[0] >= got["streamed_s"] - 60]  # the stream's last minute
    minutes = (late[-1][0] - late[0][0]) / 60 if len(late) > 1 else 0.0
    states: dict[str, int] = {}
    for f in frames.values():
        states[f.state.value] = states.get(f.state.value, 0) + 1
    return {
        "world": world.name,
        "fps": fps,
        "seconds": seconds,
        "dwell_s": dwell_s,
        "workers": workers,
        "views": len({s.view for s in got["sent"]}),
        "posted": len(got["sent"]) + len(got["refused"]),
        "accepted": len(got["sent"]),
        "accepted_fps": len(got["sent"]) / got["streamed_s"],
        "post_p50_ms": 1000 * _pct(got["latencies"], 0.5),
        "post_p95_ms": 1000 * _pct(got["latencies"], 0.95),
        "refused_429": len(got["refused"]),
        "refused_429_after_10s": sum(t > 10 for t in got["refused"]),
        "queue_max": max((q for _, q in depth), default=0),
        "queue_last_60s_first_last": (last_minute[0], last_minute[-1]) if last_minute else None,
        "queue_at_end_of_stream": last_minute[-1] if last_minute else None,
        "drained_after_s": got["drained_s"] - got["streamed_s"],
        "states": states,
        "lag_keyframe_p50_s": _pct(lag, 0.5),
        "lag_keyframe_p95_s": _pct(lag, 0.95),
        "lag_any_p95_s": _pct(decided, 0.95),
        "skipped_ttl_s": skipped_ttl_s,
        "disk_mb_per_min_last_60s": (late[-1][1] - late[0][1]) / 1e6 / minutes if minutes else 0.0,
        "stored_mb_per_min_last_60s": (
            (late[-1][2] - late[0][2]) / 1e6 / minutes if minutes else 0.0
        ),
        "disk_mb_total": (disk[-1][1] - disk_start) / 1e6 if disk else 0.0,
        "scores": {
            "segmentation": scores["segmentation"],
            "association": {k: v for k, v in scores["association"].items() if k != "instance_only"},
            "counts": scores["counts"],
        },
    }


def baseline(world_name: str, views: int, workers: int) -> dict[str, Any]:
    """Each view posted once and every frame processed (``bench discovery --limit``)."""
    from bench.discovery import run as discovery

    r = discovery(world_name, workers=workers, limit=views, show_progress=False)
    return {
        "segmentation": r["segmentation"],
        "association": {k: v for k, v in r["association"].items() if k != "instance_only"},
        "counts": r["counts"],
    }


def format_report(r: dict[str, Any], base: dict[str, Any] | None) -> str:
    lines = [
        f"stream benchmark: {r['world']}, {r['fps']:g} frames/s for {r['seconds']:g} s, "
        f"{r['dwell_s']:g} s at each view ({r['views']} views), {r['workers']} workers",
        f"posted / accepted                       {r['posted']} / {r['accepted']} "
        f"({r['accepted_fps']:.1f} accepted/s; POST p50 {r['post_p50_ms']:.0f} ms, "
        f"p95 {r['post_p95_ms']:.0f} ms)",
        f"429s (after the first 10 s)             {r['refused_429']} "
        f"({r['refused_429_after_10s']})",
        f"queue depth: max; last 60 s first/last  {r['queue_max']}; "
        f"{r['queue_last_60s_first_last']}",
        f"queue drained after the stream          {r['drained_after_s']:.1f} s",
        f"frames by state                         {r['states']}",
        f"lag POST -> processed, keyframes        p50 {r['lag_keyframe_p50_s']:.2f} s, "
        f"p95 {r['lag_keyframe_p95_s']:.2f} s (any frame decided: p95 {r['lag_any_p95_s']:.2f} s)",
        f"growth over the stream's last 60 s       {r['stored_mb_per_min_last_60s']:.1f} MB/min "
        f"stored, {r['disk_mb_per_min_last_60s']:.1f} MB/min on disk ({r['disk_mb_total']:.0f} MB "
        f"in all; skipped frames' images kept {r['skipped_ttl_s']:g} s)",
    ]
    rows = [("stream (keyframes)", r["scores"])] + ([("each view once", base)] if base else [])
    lines.append(f"{'':24s} seg P / R      classwise  intra  inter  instances  classes")
    for name, s in rows:
        a, seg, c = s["association"], s["segmentation"], s["counts"]
        lines.append(
            f"{name:24s} {seg['precision']:.3f} / {seg['recall']:.3f}  "
            f"{a['classwise_precision']:.3f}      {a['intra_instance_recall']:.3f}  "
            f"{a['inter_instance_recall']:.3f}  "
            f"{c['found_instances']:>4d} of {c['true_instances']:<4d}"
            f"{c['found_classes']:>3d} of {c['true_classes']}"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="objectworld bench stream", description=__doc__)
    parser.add_argument("world", nargs="?", default="office")
    parser.add_argument("--fps", type=float, default=30.0)
    parser.add_argument("--seconds", type=float, default=120.0)
    parser.add_argument("--dwell", type=float, default=3.0, help="seconds at each view (3)")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument(
        "--skipped-ttl", type=float, default=30.0,
        help="seconds the service keeps a skipped frame's images (30; the service's default "
        "is an hour, longer than a benchmark)",
    )  # fmt: skip
    parser.add_argument("--cache", type=Path, default=CACHE, help=f"renders kept here ({CACHE})")
    parser.add_argument("--no-baseline", action="store_true", help="skip each-view-once run")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    r = run(args.world, fps=args.fps, seconds=args.seconds, dwell_s=args.dwell,
            workers=args.workers, cache=args.cache, skipped_ttl_s=args.skipped_ttl)  # fmt: skip
    base = None if args.no_baseline else baseline(args.world, r["views"], args.workers)
    if args.json:
        print(json.dumps({**r, "baseline": base}, indent=2, default=str))
    else:
        print(format_report(r, base))


if __name__ == "__main__":
    main()
