"""A worker process with test job kinds (``record``, ``hang_once``, ``fail``), for the
multi-process queue tests: ``python tests/helpers/queue_worker.py URI DB``."""

from __future__ import annotations

import argparse
import os
import time
from typing import Any

import pymongo

from service.queue.manager import JobManager
from service.queue.registry import JobContext, JobRegistry
from service.queue.retry import RetryPolicy
from service.store import Store
from worker.main import Worker, install_signal_handlers


def record(ctx: JobContext, params: dict[str, Any]) -> dict[str, Any]:
    runs = ctx.store.db["runs"]
    runs.insert_one({"job": ctx.job.id, "pid": os.getpid(), "began": time.time()})
    time.sleep(float(params.get("sleep_s", 0.0)))
    runs.update_one({"job": ctx.job.id}, {"$set": {"ended": time.time()}})
    return {"pid": os.getpid()}


def hang_once(ctx: JobContext, params: dict[str, Any]) -> dict[str, Any]:
    """First attempt announces itself and hangs (to be killed); later attempts finish."""
    ctx.store.db["runs"].insert_one(
        {"job": ctx.job.id, "pid": os.getpid(), "attempt": ctx.job.attempts}
    )
    if ctx.job.attempts == 1:
        time.sleep(600)
    return {"attempt": ctx.job.attempts}


def fail(ctx: JobContext, params: dict[str, Any]) -> None:
    raise RuntimeError(f"always fails ({params.get('why', 'by design')})")


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("uri")
    parser.add_argument("db")
    parser.add_argument("--lease-s", type=float, default=2.0)
    parser.add_argument("--idle-exit", action="store_true")
    parser.add_argument("--jobs", type=int, default=1, help="job slots")
    args = parser.parse_args()
    client: pymongo.MongoClient[dict[str, Any]] = pymongo.MongoClient(args.uri, tz_aware=True)
    db = client[args.db]
    registry = JobRegistry()
    registry.register("record", record)
    registry.register("hang_once", hang_once)
    registry.register("fail", fail)
    worker = Worker(
        Store(db),
        JobManager(db, lease_s=args.lease_s),
        registry,
        policy=RetryPolicy(max_attempts=3, base_delay_s=0.0),
        poll_interval_s=0.05,
        heartbeat_interval_s=args.lease_s / 4,
        maintenance_interval_s=0.5,
        slots=args.jobs,
    )
    install_signal_handlers(worker)
    worker.run(idle_exit=args.idle_exit)


if __name__ == "__main__":
    main()
