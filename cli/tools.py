"""CLI commands that drive a running service or the simulator: ``sim``, ``import``,
``bench``, ``query``. They speak HTTP through the client (``--url``, ``--api-key`` or
``OBJECTWORLD_API_KEY``)."""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path
from typing import Any

from tqdm import tqdm

from api.client import DEFAULT_URL, ApiError, Client
from service.settings import Settings


def _resolution(text: str | None) -> tuple[int, int] | None:
    if not text:
        return None
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError as exc:
        raise SystemExit(f"--resolution must be WIDTHxHEIGHT, got {text!r}") from exc
    return w, h


def service_url(args: argparse.Namespace, settings: Settings) -> str:
    """Where the service is, in one place: --url, else ``OBJECTWORLD_URL`` (or ``url`` in
    the config file), else this host at ``OBJECTWORLD_PORT`` (8000), where `up` serves."""
    if getattr(args, "url", None):
        return str(args.url)
    if settings.url:
        return settings.url
    host = settings.host if settings.host not in ("", "0.0.0.0", "::") else "127.0.0.1"
    return f"http://{host}:{settings.port}"


def _client(args: argparse.Namespace, settings: Settings) -> Client:
    key = args.api_key or os.environ.get("OBJECTWORLD_API_KEY")
    if not key:
        raise SystemExit("give --api-key or set OBJECTWORLD_API_KEY")
    args.url = service_url(args, settings)  # for the messages that name it
    return Client(args.url, key)


def cmd_sim_render(args: argparse.Namespace, settings: Settings) -> int:
    from sim.dataset import write_dataset
    from sim.patrol import plan_views
    from sim.world import load_world

    world = load_world(args.world)
    res = _resolution(args.resolution)
    camera = world.camera.scaled(*res) if res else world.camera
    bar = tqdm(total=len(plan_views(world)), desc=f"render {world.name}", unit="frame")
    gt = write_dataset(world, Path(args.out), camera=camera,
                       progress=lambda n, total: bar.update(1))  # fmt: skip
    bar.close()
    print(f"{len(gt['frames'])} frames of {world.name} in {args.out} "
          f"({len(gt['objects'])} objects, {world.sessions} sessions); ground truth in "
          f"{Path(args.out) / 'world.json'}")  # fmt: skip
    return 0


def cmd_sim_generate(args: argparse.Namespace, settings: Settings) -> int:
    from sim.generate import generate_world, to_toml
    from sim.world import WorldError, parse_world

    try:
        raw = generate_world(args.seed, classes=args.classes, objects=args.objects,
                             sessions=args.sessions, rooms=args.rooms)  # fmt: skip
        parse_world(raw)  # what is written loads
    except (ValueError, WorldError) as exc:
        raise SystemExit(f"objectworld sim generate: {exc}") from exc
    text = to_toml(raw)
    if args.out == "-":
        sys.stdout.write(text)
    else:
        Path(args.out).write_text(text)
        confusers = sum(1 for c in raw["classes"] if "confuses" in c)
        print(f"{raw['name']}: {len(raw['rooms'])} rooms, {len(raw['furniture'])} pieces of "
              f"furniture, {len(raw['classes'])} classes ({confusers} confusers), "
              f"{sum(c['instances'] for c in raw['classes'])} objects -> {args.out}")  # fmt: skip
    return 0


def cmd_sim_patrol(args: argparse.Namespace, settings: Settings) -> int:
    from sim.patrol import plan_views
    from sim.robot import patrol
    from sim.world import load_world

    world = load_world(args.world)
    res = _resolution(args.resolution)
    camera = world.camera.scaled(*res) if res else world.camera
    total = min(len(plan_views(world)), args.limit or 10**9)
    with _client(args, settings) as client:
        bar = tqdm(total=total, desc=f"patrol {world.name}", unit="frame")
        frames = []
        for _, accepted in patrol(world, client, map_id=args.map, camera=camera,
                                  rate_hz=args.rate, limit=args.limit,
                                  robot_id=args.robot):  # fmt: skip
            frames.append(accepted.frame_id)
            bar.update(1)
        bar.close()
        print(f"posted {len(frames)} frames to map {args.map or world.name}")
    if args.wait:
        _wait_frames(args, settings, frames)
    return 0


def cmd_import_tum(args: argparse.Namespace, settings: Settings) -> int:
    from sim.importer import import_tum
    from sim.registration import SEVEN_SCENES_KINECT
    from sim.tum import SequenceError, read_sequence

    directory = Path(args.directory)
    try:
        total = sum(1 for _ in read_sequence(directory))
        with _client(args, settings) as client:
            bar = tqdm(total=min(total, args.limit or total), desc="import", unit="frame")
            accepted = import_tum(directory, client, robot_id=args.robot, map_id=args.map,
                                  intrinsics=args.intrinsics, depth_scale=args.depth_scale,
                                  limit=args.limit, rate_hz=args.rate, progress=bar.update,
                                  depth_to_color=SEVEN_SCENES_KINECT if args.register_7scenes
                                  else None)  # fmt: skip
            bar.close()
    except SequenceError as exc:
        raise SystemExit(f"objectworld import tum: {exc}") from exc
    print(f"posted {len(accepted)} frames of {directory} to map {args.map}")
    if args.wait:
        _wait_frames(args, settings, [a.frame_id for a in accepted])
    return 0


def _wait_frames(args: argparse.Namespace, settings: Settings, frame_ids: list[str]) -> None:
    """Follow the frames until processed, with a bar (a robot key may: its own frames)."""
    with _client(args, settings) as client, tqdm(
        total=len(frame_ids), desc="processing", unit="frame"
    ) as bar:
        states = client.wait_for_frames(frame_ids, on_finished=lambda _: bar.update(1))
    failed = sum(f.state.value != "processed" for f in states)
    print("all processed" + (f" ({failed} failed or cancelled)" if failed else ""))


def cmd_bench_segmentation(args: argparse.Namespace, settings: Settings) -> int:
    from bench.mosd import format_mosd, run_mosd

    if args.dataset != "mosd":
        raise SystemExit("the segmentation benchmark knows the 'mosd' layout")
    for directory in args.directories:
        if not Path(directory).is_dir():
            raise SystemExit(f"objectworld bench segmentation: {directory} is not a directory")
    result = run_mosd([Path(d) for d in args.directories], url=args.url, api_key=args.api_key,
                      workers=args.workers or 2, baseline=args.baseline,
                      explain=args.explain or bool(args.crops),
                      crops=Path(args.crops) if args.crops else None,
                      show_progress=not args.json)  # fmt: skip
    print(json.dumps(result, indent=1) if args.json else format_mosd(result, args.verbose))
    return 0


def cmd_bench_kitchen(args: argparse.Namespace, settings: Settings) -> int:
    from bench.realdata import format_kitchen, run_kitchen

    result = run_kitchen(Path(args.directory), url=args.url, api_key=args.api_key,
                         workers=args.workers or 2, floor_z_m=args.floor_z,
                         crops=Path(args.crops) if args.crops else None, limit=args.limit,
                         show_progress=not args.json, register=not args.raw_depth)  # fmt: skip
    print(json.dumps(result, indent=1) if args.json else format_kitchen(result))
    return 0


def cmd_bench_recluster(args: argparse.Namespace, settings: Settings) -> int:
    from bench.reclustering import format_table, run

    result = run(args.world, workers=args.workers or 2, n_scans=args.scans,
                 show_progress=not args.json)  # fmt: skip
    print(json.dumps(result, indent=1, default=str) if args.json else format_table(result))
    return 0


def last_seen_sentence(kind: str, obj_id: int, client: Client) -> str:
    """ "class 3 (4 instances) was last seen 2026-12-14 10:31:07 on kitchen table at (2.41,
    0.87, 0.76), frame f_000812"."""
    if kind == "class":
        info: Any = client.get_class(obj_id)
        seen = client.class_last_seen(obj_id)
        n = info.instance_count
        label = f"class {info.class_id} ({n} instance{'s' if n != 1 else ''})"
    else:
        info = client.get_instance(obj_id)
        seen = client.instance_last_seen(obj_id)
        label = f"instance {info.instance_id}" + (
            f" (class {info.class_id})" if info.class_id else ""
        )
    if seen.resolved_from:
        label += f" [asked for {kind} {seen.resolved_from}, merged into it]"
    where = f"on {seen.region}" if seen.region else f"on plane {seen.plane_id} of map {seen.map_id}"
    p = seen.position
    stamp = seen.stamp.strftime("%Y-%m-%d %H:%M:%S")
    at = f"({p.x:.2f}, {p.y:.2f}, {p.z:.2f})"
    return f"{label} was last seen {stamp} {where} at {at}, frame {seen.frame_id}"


def _instance_line(i: Any) -> str:
    p = i.last_seen.position if i.last_seen else None
    where = f" at ({p.x:.2f}, {p.y:.2f}, {p.z:.2f})" if p else ""
    return f"instance {i.instance_id}: class {i.class_id}, {i.sightings} sightings{where}"


def _print_rows(args: argparse.Namespace, rows: list[Any], line: Any) -> None:
    """One line a row, or with --json one JSON array of the API's objects."""
    if args.json:
        print(json.dumps([r.model_dump(mode="json") for r in rows], indent=1))
    else:
        for r in rows:
            print(line(r))


def cmd_query(args: argparse.Namespace, settings: Settings) -> int:
    with _client(args, settings) as client:
        try:
            if args.query_command == "last-seen":
                kind, obj_id = (
                    ("class", args.class_id) if args.class_id else ("instance", args.instance)
                )
                if obj_id is None:
                    raise SystemExit("give --class N or --instance N")
                print(last_seen_sentence(kind, obj_id, client))
            elif args.query_command in ("classes", "instances"):
                if args.map is not None:
                    client.get_map(args.map)  # an unknown map is an error, not "nothing"
                instances = client.list_instances(map_id=args.map)
                if args.query_command == "classes":
                    in_map = {i.class_id for i in instances}
                    classes = [c for c in client.list_classes()
                               if args.map is None or c.class_id in in_map]  # fmt: skip
                    _print_rows(args, classes, lambda c: (
                        f"class {c.class_id}: {c.instance_count} instances "
                        f"{c.instance_ids}, {c.sightings} sightings"))  # fmt: skip
                else:
                    _print_rows(args, instances, _instance_line)
        except ApiError as exc:
            print(f"objectworld query: {exc.message}", file=sys.stderr)
            return 1
    return 0


def add_commands(sub: Any, add: Any) -> None:
    """Register the commands on the main parser's subparsers."""

    def http(p: argparse.ArgumentParser) -> None:
        p.add_argument("--url", help="service URL (default: $OBJECTWORLD_URL, else "
                       f"http://127.0.0.1:$OBJECTWORLD_PORT, {DEFAULT_URL})")  # fmt: skip
        p.add_argument("--api-key", help="API key (default: $OBJECTWORLD_API_KEY)")

    p = add("sim", None, "the synthetic world")
    sim = p.add_subparsers(dest="sim_command", required=True)
    s = sim.add_parser("render", help="write a patrol as a TUM RGB-D dataset with ground truth")
    s.set_defaults(func=cmd_sim_render)
    s.add_argument("world")
    s.add_argument("--out", required=True)
    s.add_argument("--resolution", help="WIDTHxHEIGHT (default: the world's, 640x480)")
    s = sim.add_parser("generate", help="write a world drawn at random (with confusers)")
    s.set_defaults(func=cmd_sim_generate)
    s.add_argument("--seed", type=int, required=True, help="the same seed, the same world")
    s.add_argument("--classes", type=int, default=16, help="object classes, confusers among them")
    s.add_argument("--objects", type=int, default=50, help="objects placed")
    s.add_argument("--sessions", type=int, default=6, help="patrols, with moves between them")
    s.add_argument("--rooms", type=int, default=3)
    s.add_argument("--out", default="-", help="TOML file to write (default: standard output)")
    s = sim.add_parser("patrol", help="drive a running service: render and POST the patrol")
    s.set_defaults(func=cmd_sim_patrol)
    s.add_argument("world")
    http(s)
    s.add_argument("--map", help="map id (default: the world's name)")
    s.add_argument("--rate", type=float, help="frames per second (default: as fast as it can)")
    s.add_argument("--limit", type=int)
    s.add_argument("--resolution")
    s.add_argument("--robot", default="sim", help="robot_id of the frames (default sim)")
    s.add_argument("--wait", action="store_true",
                   help="wait until every frame is processed (a robot key will do)")  # fmt: skip

    p = add("import", None, "import recorded data through the HTTP API")
    imp = p.add_subparsers(dest="import_command", required=True)
    s = imp.add_parser(
        "tum", help="POST a TUM RGB-D sequence (rgb.txt, depth.txt, groundtruth.txt)"
    )
    s.set_defaults(func=cmd_import_tum)
    s.add_argument("directory")
    s.add_argument("--robot", required=True)
    s.add_argument("--map", required=True)
    http(s)
    s.add_argument("--intrinsics", help="fx,fy,cx,cy[,width,height] (default: camera.json or "
                                        "the freiburg1/2/3 values)")  # fmt: skip
    s.add_argument("--depth-scale", type=float, help="depth units per metre (TUM: 5000)")
    s.add_argument("--register-7scenes", action="store_true",
                   help="re-project raw Kinect depth into the colour camera with the "
                        "calibration estimated on 7-Scenes (sim/registration.py)")  # fmt: skip
    s.add_argument("--limit", type=int)
    s.add_argument("--rate", type=float)
    s.add_argument("--wait", action="store_true")

    add_batch_commands(sub, add)

    p = add("query", None, "ask a running service about the discovered world")
    q = p.add_subparsers(dest="query_command", required=True)
    s = q.add_parser("last-seen", help="one line: where and when a class or instance was seen")
    s.set_defaults(func=cmd_query)
    s.add_argument("--class", dest="class_id", type=int)
    s.add_argument("--instance", type=int)
    http(s)
    for name in ("classes", "instances"):
        s = q.add_parser(name, help=f"list {name}")
        s.set_defaults(func=cmd_query)
        s.add_argument("--map", help=f"only the {name} seen in this map (an unknown map fails)")
        s.add_argument("--json", action="store_true", help="print the API's objects as JSON")
        http(s)


def _param(text: str) -> tuple[str, Any]:
    key, sep, value = text.partition("=")
    if not sep or not key:
        raise SystemExit(f"--param takes KEY=VALUE, got {text!r}")
    try:
        return key, json.loads(value)
    except json.JSONDecodeError:
        return key, value


def _follow(client: Client, job_id: str, desc: str) -> Any:
    """A progress bar over a job's reported progress until it finishes."""
    bar = tqdm(total=100, desc=desc, unit="%", bar_format="{l_bar}{bar}| {n:.0f}% {postfix}")

    def show(job: Any) -> None:
        if job.progress is not None:
            bar.n = round(100 * job.progress.fraction)
            bar.set_postfix_str(job.progress.stage)
            bar.refresh()

    job = client.wait_for_job(job_id, on_progress=show)
    bar.close()
    return job


def cmd_recluster(args: argparse.Namespace, settings: Settings) -> int:
    params = dict(_param(p) for p in args.param or [])
    with _client(args, settings) as client:
        try:
            accepted = client.recluster(args.map, args.algo, params, start=args.from_,
                                        end=args.to, activate=args.activate)  # fmt: skip
            print(f"clustering {accepted.clustering_id}: job {accepted.job_id}")
            if not args.wait:
                return 0
            job = _follow(client, accepted.job_id, f"recluster {args.map} ({args.algo})")
            if job.state != "done":
                print(f"job {job.job_id} {job.state}: {job.error}", file=sys.stderr)
                return 1
            c = client.get_clustering(accepted.clustering_id)
        except ApiError as exc:
            print(f"objectworld recluster: {exc.message}", file=sys.stderr)
            return 1
    m = c.metrics
    line = (f"clustering {c.clustering_id} ({c.algorithm}, {c.state.value}): {m.get('segments')} "
            f"segments -> {m.get('instances')} instances, {m.get('classes')} classes")  # fmt: skip
    if "classwise_precision" in m:
        p, intra, inter = (m[k] for k in ("classwise_precision", "intra_instance_recall",
                                          "inter_instance_recall"))  # fmt: skip
        line += f"; vs labels: precision {p:.3f}, intra {intra:.3f}, inter {inter:.3f}"
    print(line)
    for level in ("instances", "classes"):
        counts = (c.diff.get(level) or {}).get("counts")
        if counts:
            print(f"  {level} vs active: " + ", ".join(f"{k} {v}" for k, v in counts.items()))
    return 0


def cmd_scheduler(args: argparse.Namespace, settings: Settings) -> int:
    import signal
    import threading

    from migrations.runner import pending
    from service.db import open_database
    from service.queue.manager import JobManager
    from service.scheduler import Scheduler
    from service.store import Store

    stop = threading.Event()
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    with open_database(settings, appname="objectworld-scheduler") as conn:
        if missing := pending(conn.db):
            print(f"migrations pending ({missing[0].id}): run `objectworld migrate`",
                  file=sys.stderr)  # fmt: skip
            return 2
        jobs = JobManager(conn.db, lease_s=settings.job_lease_s,
                          default_max_attempts=settings.job_max_attempts)  # fmt: skip
        Scheduler(
            Store(conn.db, blob_dir=settings.blob_files_dir),
            jobs,
            compact_interval_s=settings.compact_interval_s,
            processed_images_keep_days=settings.processed_images_keep_days,
        ).run(stop)
    return 0


def add_batch_commands(sub: Any, add: Any) -> None:
    p = add("recluster", cmd_recluster, "recluster a map's segments (a new clustering version)")
    p.add_argument("--map", required=True)
    p.add_argument("--algo", default="graph", choices=["graph", "dp-words", "kmeans-words"])
    p.add_argument("--param", action="append", metavar="KEY=VALUE",
                   help="algorithm parameter, e.g. histogram=0.25, n_scans=1000, k=20")  # fmt: skip
    p.add_argument("--from", dest="from_", help="only segments seen from (RFC 3339)")
    p.add_argument("--to", help="only segments seen until (RFC 3339)")
    p.add_argument("--activate", action="store_true", help="make it the live graph when done")
    p.add_argument("--wait", action="store_true", help="show progress until it is done")
    p.add_argument("--url", default=DEFAULT_URL, help=f"service URL (default {DEFAULT_URL})")
    p.add_argument("--api-key", help="operator key (default: $OBJECTWORLD_API_KEY)")
    add("scheduler", cmd_scheduler, "run the scheduler (fires stored schedules as jobs)")


def cmd_bench_stream(args: argparse.Namespace, settings: Settings) -> int:
    from bench.stream import main

    main(list(args.rest))
    return 0


def add_bench_commands(bench_sub: Any) -> None:
    b = bench_sub.add_parser("segmentation", help="segmentation P/R on labelled real scenes")
    b.set_defaults(func=cmd_bench_segmentation)
    b.add_argument("dataset", choices=["mosd"])
    b.add_argument("directories", nargs="+", metavar="DIR", help="labelled sets, each scored")
    b.add_argument("--verbose", action="store_true", help="a row per scene (and per miss)")
    b.add_argument("--baseline", action="store_true",
                   help="also score the naive Open3D segmenter (plane + DBSCAN)")  # fmt: skip
    b.add_argument("--explain", action="store_true",
                   help="say where each missed object was lost")  # fmt: skip
    b.add_argument("--crops", metavar="DIR", help="write a crop of each missed object here")
    b = bench_sub.add_parser("kitchen", help="discovery on the static kitchen sequence")
    b.set_defaults(func=cmd_bench_kitchen)
    b.add_argument("directory")
    b.add_argument("--floor-z", type=float, default=-1.5, help="the map's floor height (m)")
    b.add_argument("--crops", help="write crops of the most seen instances here")
    b.add_argument("--limit", type=int)
    b.add_argument("--raw-depth", action="store_true",
                   help="post the depth as recorded (7-Scenes: not registered)")  # fmt: skip
    b = bench_sub.add_parser("recluster", help="sweep, graph, dp-words and K-means on a world")
    b.set_defaults(func=cmd_bench_recluster)
    b.add_argument("world", help="tiny, office, warehouse-shelves or a world TOML file")
    b.add_argument("--scans", type=int, default=5000, help="dp-words Gibbs scans (paper: 5000)")
    b.add_argument("--workers", type=int)
    b.add_argument("--json", action="store_true")
    b = bench_sub.add_parser(
        "stream", add_help=False, help="a robot streaming at camera rate (python -m bench.stream)"
    )
    b.set_defaults(func=cmd_bench_stream)
    b.add_argument("rest", nargs=argparse.REMAINDER, help="WORLD --fps --seconds --dwell ...")
    for parser in bench_sub.choices.values():
        if parser.get_default("func") in (cmd_bench_segmentation, cmd_bench_kitchen):
            parser.add_argument("--url")
            parser.add_argument("--api-key")
            parser.add_argument("--workers", type=int)
            parser.add_argument("--json", action="store_true")
