"""The ``objectworld`` command: up, api, worker, migrate, db, keys, demo (and later more)."""

from __future__ import annotations

import argparse
import logging
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

import httpx

from api.client import ApiError
from cli.tools import add_bench_commands, add_commands
from service.errors import ServiceError
from service.logs import configure_logging
from service.settings import Settings, load_settings
from sim.world import WorldError

log = logging.getLogger("objectworld")

Command = Callable[[argparse.Namespace, Settings], int]


def _settings(args: argparse.Namespace) -> Settings:
    overrides = {}
    for name in ("host", "port", "workers", "worker_jobs", "data_dir"):
        value = getattr(args, name, None)
        if value is not None:
            overrides[name] = value
    return load_settings(args.config, **overrides)


def cmd_up(args: argparse.Namespace, settings: Settings) -> int:
    from cli.supervisor import Supervisor

    return Supervisor(settings, config_file=args.config).run()


def cmd_api(args: argparse.Namespace, settings: Settings) -> int:
    import uvicorn

    from api.main import create_app

    uvicorn.run(
        create_app(settings),
        host=settings.host,
        port=settings.port,
        log_level=settings.log_level.lower(),
        access_log=False,
    )
    return 0


def cmd_worker(args: argparse.Namespace, settings: Settings) -> int:
    from worker.memory import freeze_startup_objects, keep_freed_memory
    from worker.threads import limit_native_threads

    limit_native_threads(settings.worker_threads)  # before the perception code loads
    keep_freed_memory()
    from migrations.runner import pending
    from service.db import open_database
    from service.queue.manager import JobManager
    from service.queue.retry import RetryPolicy
    from service.store import Store
    from worker.jobs import build_registry
    from worker.main import Worker, install_signal_handlers

    with open_database(settings, appname="objectworld-worker") as conn:
        if missing := pending(conn.db):
            log.error("migrations pending (%s): run `objectworld migrate`", missing[0].id)
            return 2
        worker = Worker(
            Store(conn.db, blob_dir=settings.blob_files_dir),
            JobManager(
                conn.db,
                lease_s=settings.job_lease_s,
                default_max_attempts=settings.job_max_attempts,
            ),
            build_registry(),
            policy=RetryPolicy(
                max_attempts=settings.job_max_attempts,
                base_delay_s=settings.retry_base_delay_s,
                max_delay_s=settings.retry_max_delay_s,
            ),
            poll_interval_s=settings.poll_interval_s,
            heartbeat_interval_s=settings.heartbeat_interval_s,
            slots=settings.worker_jobs,
        )
        install_signal_handlers(worker)
        freeze_startup_objects()
        worker.run(max_jobs=args.max_jobs, idle_exit=args.idle_exit)
    return 0


def cmd_migrate(args: argparse.Namespace, settings: Settings) -> int:
    from migrations.runner import applied_ids, discover
    from service.bootstrap import prepare_database
    from service.db import open_database

    with open_database(settings, appname="objectworld-migrate") as conn:
        if args.status:
            done = applied_ids(conn.db)
            for m in discover():
                print(f"{'applied' if m.id in done else 'pending'}  {m.id}  {m.description}")
            return 0
        applied = prepare_database(conn.db, settings)
        print(
            f"applied {len(applied)} migration(s)" + (": " + ", ".join(applied) if applied else "")
        )
    return 0


def cmd_db(args: argparse.Namespace, settings: Settings) -> int:
    import signal
    import threading

    from service.embedded import EmbeddedMongo

    if args.action == "usage":
        return _db_usage(settings)
    stop = threading.Event()
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    with EmbeddedMongo(settings.data_dir, port=args.db_port) as server:
        print(f"embedded database at {server.uri} (data in {server.data_dir}); Ctrl-C stops it")
        while not stop.wait(0.5):
            if server.process is None or server.process.poll() is not None:
                return 1
    return 0


def _db_usage(settings: Settings) -> int:
    """Bytes per collection of the service's database (GridFS: fs.files + fs.chunks), and
    of the blob files beside the embedded database."""
    from service.db import open_database
    from service.store import Store

    with open_database(settings, appname="objectworld-db-usage") as conn:
        usage = Store(conn.db, blob_dir=settings.blob_files_dir).usage()
    print(f"{'collection':24s} {'documents':>10s} {'MB':>10s} {'stored MB':>10s} {'index MB':>9s}")
    for name, u in usage.items():
        print(f"{name:24s} {u['documents']:10d} {u['bytes'] / 1e6:10.1f} "
              f"{u['storage_bytes'] / 1e6:10.1f} {u['index_bytes'] / 1e6:9.1f}")  # fmt: skip
    total = sum(u["bytes"] for u in usage.values())
    print(f"{'total':24s} {'':10s} {total / 1e6:10.1f}")
    return 0


def cmd_keys(args: argparse.Namespace, settings: Settings) -> int:
    from models.keys import Role
    from service.bootstrap import prepare_database
    from service.db import open_database, redact
    from service.store.keys import ApiKeyRepository

    fresh = not settings.mongodb_uri and not (Path(settings.data_dir) / "db").exists()
    if fresh and not getattr(args, "init", False):
        raise ServiceError(
            f"no database in {Path(settings.data_dir).resolve()}: point --data-dir (or "
            "OBJECTWORLD_DATA_DIR) at the service's, or OBJECTWORLD_MONGODB_URI at its "
            "MongoDB; --init creates a new one here",
            field="data_dir",
        )
    with open_database(settings, appname="objectworld-keys") as conn:
        prepare_database(conn.db, settings)
        keys = ApiKeyRepository(conn.db)
        where = (f"MongoDB at {redact(settings.mongodb_uri)}" if settings.mongodb_uri
                 else f"the embedded database in {Path(settings.data_dir).resolve()}")  # fmt: skip
        print(f"# {where}", file=sys.stderr)
        if args.keys_command == "create":
            if args.robot and args.role != "robot":
                raise ServiceError("--robot applies to robot keys only", field="robot")
            plaintext, doc = keys.create(Role(args.role), name=args.name, robot_id=args.robot)
            print(plaintext)
            print(
                f"# key {doc.id}, role {doc.role.value}: shown once, store it now", file=sys.stderr
            )
        elif args.keys_command == "list":
            for doc in keys.list_all():
                state = "revoked" if doc.revoked_at else "active"
                robot = f" robot={doc.robot_id}" if doc.robot_id else ""
                print(f"{doc.id}  {doc.role.value:8s}  {state:7s}  {doc.name}{robot}")
        elif args.keys_command == "revoke":
            if not keys.revoke(args.key_id):
                print(f"no active key {args.key_id}", file=sys.stderr)
                return 1
            print(f"revoked {args.key_id}")
    return 0


def cmd_demo(args: argparse.Namespace, settings: Settings) -> int:
    from cli.demo import run_demo

    return run_demo(settings, keep_data=args.keep, port=args.port)


def cmd_bench_discovery(args: argparse.Namespace, settings: Settings) -> int:
    import json

    from bench.discovery import format_table, run

    resolution = None
    if args.resolution:
        width, height = (int(v) for v in args.resolution.split("x"))
        resolution = (width, height)
    if args.generated:
        from bench.generated import format_generated, run_generated

        if args.world:
            raise SystemExit("give a world or --generated N, not both")
        many = run_generated(
            args.generated, args.seed, url=args.url, api_key=args.api_key,
            workers=args.workers or 2, worker_jobs=args.worker_jobs,
            worker_cores=_cores(args.worker_cores), resolution=resolution, limit=args.limit,
            show_progress=not args.json, render_first=not args.live,
            disappearance=not args.no_disappearance,
        )  # fmt: skip
        print(json.dumps(many, indent=1) if args.json else format_generated(many))
        return 0
    if not args.world:
        raise SystemExit("give a world (tiny, office, clutter, a TOML file) or --generated N")
    result = run(
        args.world,
        url=args.url,
        api_key=args.api_key,
        workers=args.workers or 2,
        worker_jobs=args.worker_jobs,
        worker_cores=_cores(args.worker_cores),
        resolution=resolution,
        limit=args.limit,
        show_progress=not args.json,
        render_first=not args.live,
        disappearance=not args.no_disappearance,
    )
    print(json.dumps(result, indent=1) if args.json else format_table(result))
    return 0


def _cores(text: str | None) -> set[int] | None:
    """``--worker-cores 1`` or ``2,3`` as a set of core numbers."""
    if not text:
        return None
    try:
        return {int(c) for c in text.split(",")}
    except ValueError:
        raise SystemExit(f"--worker-cores takes core numbers and commas: {text!r}") from None


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="objectworld", description="objectworld: object discovery world model service"
    )
    parser.add_argument("--config", type=Path, help="TOML settings file (OBJECTWORLD_CONFIG)")
    parser.add_argument("--data-dir", type=Path, help="data dir of the embedded database")
    sub = parser.add_subparsers(dest="command", required=True)

    def add(name: str, func: Command | None, help_text: str) -> argparse.ArgumentParser:
        p = sub.add_parser(name, help=help_text, description=help_text)
        if func is not None:
            p.set_defaults(func=func)
        return p

    p = add("up", cmd_up, "run database (embedded if no URI), API and workers until Ctrl-C")
    p.add_argument("--host")
    p.add_argument("--port", type=int)
    p.add_argument("--workers", type=int)
    p.add_argument("--worker-jobs", type=int, help="jobs each worker runs at a time")
    p = add("api", cmd_api, "run the HTTP API only")
    p.add_argument("--host")
    p.add_argument("--port", type=int)
    p = add("worker", cmd_worker, "run one worker process")
    p.add_argument("--max-jobs", type=int, help="exit after this many jobs")
    p.add_argument("--idle-exit", action="store_true", help="exit when the queue is empty")
    p.add_argument(
        "--jobs", dest="worker_jobs", type=int, help="jobs run at a time, one thread each"
    )
    p = add("migrate", cmd_migrate, "apply pending migrations")
    p.add_argument("--status", action="store_true", help="list migrations and their state")
    p = add("db", cmd_db, "run only the embedded database in the foreground; or: db usage")
    p.add_argument("action", nargs="?", choices=["serve", "usage"], default="serve",
                   help="serve (default): run it; usage: bytes per collection")  # fmt: skip
    p.add_argument("--db-port", type=int, default=27017)
    p = add("keys", cmd_keys, "manage API keys (talks to the database directly)")
    keys_sub = p.add_subparsers(dest="keys_command", required=True)
    k = keys_sub.add_parser("create", help="create a key and print it")
    k.add_argument("--init", action="store_true",
                   help="create the embedded database if the data dir has none")  # fmt: skip
    k.add_argument("--role", required=True, choices=["robot", "operator", "admin"])
    k.add_argument("--name", default="")
    k.add_argument("--robot", help="robot keys: only this robot_id may be posted")
    keys_sub.add_parser("list", help="list keys")
    k = keys_sub.add_parser("revoke", help="revoke a key")
    k.add_argument("key_id")
    p = add("bench", None, "benchmarks that print figures")
    bench_sub = p.add_subparsers(dest="bench_command", required=True)
    b = bench_sub.add_parser("discovery", help="patrol a simulated world, score discovery")
    b.set_defaults(func=cmd_bench_discovery)
    b.add_argument(
        "world", nargs="?", help="tiny, office, clutter, warehouse-shelves or a world TOML file"
    )
    b.add_argument(
        "--generated", type=int, metavar="N",
        help="instead, N worlds drawn at random (sim generate), seeds --seed ...",
    )  # fmt: skip
    b.add_argument("--seed", type=int, default=100, help="first seed of --generated (100)")
    b.add_argument(
        "--no-disappearance", action="store_true",
        help="the map without its feature map (changes from the instance graph alone)",
    )  # fmt: skip
    b.add_argument("--url", help="use this running service instead of starting one")
    b.add_argument("--api-key", help="admin key of the service given by --url")
    b.add_argument("--workers", type=int, help="workers of the service started (default 2)")
    b.add_argument("--worker-jobs", type=int, help="jobs each worker runs at a time")
    b.add_argument(
        "--worker-cores",
        help="pin the workers to these cores (e.g. 1), the rest of the service to the others",
    )
    b.add_argument("--resolution", help="WIDTHxHEIGHT, e.g. 320x240 (default: the world's)")
    b.add_argument("--limit", type=int, help="post only the first N frames")
    b.add_argument(
        "--live",
        action="store_true",
        help="render each frame just before posting it, on the cores the service runs on "
        "(default: render them all first, as a robot renders on its own computer)",
    )
    b.add_argument("--json", action="store_true", help="print the figures as JSON")
    add_bench_commands(bench_sub)
    add_commands(sub, add)
    p = add("demo", cmd_demo, "start the service, post frames, print what it found, stop")
    p.add_argument("--keep", action="store_true", help="keep the demo's data dir")
    p.add_argument("--port", type=int, default=0, help="API port (0: a free one)")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        settings = _settings(args)
    except ServiceError as exc:
        print(f"objectworld: {exc.message}", file=sys.stderr)
        return 2
    except ValueError as exc:  # pydantic ValidationError of settings
        print(f"objectworld: invalid settings: {exc}", file=sys.stderr)
        return 2
    configure_logging(settings.log_level, settings.log_format, process=args.command)
    try:
        return int(args.func(args, settings))
    except ServiceError as exc:
        print(f"objectworld {args.command}: {exc.message}", file=sys.stderr)
        return 1
    except ApiError as exc:  # an error answer of the service: its one line
        print(f"objectworld {args.command}: {exc}", file=sys.stderr)
        return 1
    except httpx.TransportError as exc:  # no service there, or it went away
        url = getattr(args, "url", None) or "the service"
        print(f"objectworld {args.command}: cannot reach {url}: {exc}", file=sys.stderr)
        return 1
    except (FileNotFoundError, WorldError) as exc:  # e.g. sim render nosuchworld
        print(f"objectworld {args.command}: {exc}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # `objectworld query classes | head`
        sys.stderr.close()  # nothing more can be written; say nothing
        return 0
    except KeyboardInterrupt:
        return 130
