"""Operations endpoints: ``/healthz`` (alive), ``/readyz`` (database + migrations), ``/metrics``."""

from __future__ import annotations

import hmac
import math
import time
from collections.abc import Callable
from typing import Annotated

import pymongo
from fastapi import APIRouter, Header
from fastapi.responses import JSONResponse, PlainTextResponse
from pymongo.errors import PyMongoError

from api.deps import AppContext, ContextDep
from api.errors import ApiError
from service.store.frames import SKIPPED_COUNTER
from service.store.stats import StatsRepository
from service.store.usage import collection_bytes

router = APIRouter(tags=["operations"])

#: A worker whose heartbeat is older than this is not counted as alive.
WORKER_ALIVE_S = 60.0
#: /metrics reads the database at most this often
METRICS_CACHE_S = 5.0
#: bytes per collection change slowly and cost a command each: read once a minute
USAGE_CACHE_S = 60.0
#: /readyz answers within about this long, 503 when the database has not answered
READY_TIMEOUT_S = 0.8


@router.get("/healthz")
def healthz() -> dict[str, str]:
    """The process is up (no database check: that is ``/readyz``)."""
    return {"status": "ok"}


@router.get("/readyz", responses={503: {"description": "not ready"}})
def readyz(ctx: ContextDep) -> JSONResponse:
    """Ready when the database answers (within READY_TIMEOUT_S) and every migration is
    applied."""
    try:
        with pymongo.timeout(READY_TIMEOUT_S):  # not the client's 5 s server selection
            ctx.store.ping()
            missing = ctx.store.pending_migrations()
    except PyMongoError as exc:
        return JSONResponse(
            {"status": "unavailable", "database": f"unreachable: {exc}"}, status_code=503
        )
    if missing:
        return JSONResponse(
            {"status": "unavailable", "database": "ok", "pending_migrations": missing},
            status_code=503,
        )
    return JSONResponse({"status": "ok", "database": "ok", "pending_migrations": []})


def _histogram(lines: list[str], stats: StatsRepository, stat: str, name: str, text: str) -> None:
    rows, count, total = stats.histogram(stat)
    lines += [f"# HELP {name} {text}", f"# TYPE {name} histogram"]
    for bound, n in rows:
        le = "+Inf" if math.isinf(bound) else f"{bound:g}"
        lines.append(f'{name}_bucket{{le="{le}"}} {n}')
    lines += [f"{name}_sum {total:.6f}", f"{name}_count {count}"]


def _authorized(ctx: AppContext, authorization: str | None) -> None:
    key = ctx.settings.metrics_key
    if key is None:
        return
    given = (authorization or "").removeprefix("Bearer ").strip()
    if not hmac.compare_digest(given.encode(), key.get_secret_value().encode()):
        raise ApiError(401, "GET /metrics needs the metrics key (OBJECTWORLD_METRICS_KEY) "
                       "as a bearer token", field="authorization")  # fmt: skip


def _cached(
    ctx: AppContext, part: str, ttl_s: float, read: Callable[[AppContext], list[str]]
) -> list[str]:
    """``read(ctx)``, read again only after ``ttl_s``: the database parts of /metrics cost
    queries, and a scraper or several must not slow ingest."""
    now = time.monotonic()
    cached = ctx.metrics.cached.get(part)
    if cached is not None and now - cached[0] < ttl_s:
        return cached[1]
    lines = read(ctx)
    ctx.metrics.cached[part] = (now, lines)
    return lines


def _database_lines(ctx: AppContext) -> list[str]:
    """The figures read from the database: counts by state, workers, latency histograms."""
    lines = [
        "# HELP objectworld_frames Frames stored, by processing state.",
        "# TYPE objectworld_frames gauge",
    ]
    skipped = ctx.store.counters.current(SKIPPED_COUNTER)
    for state, n in sorted(ctx.store.frames.count_by_state(skipped=skipped).items()):
        lines.append(f'objectworld_frames{{state="{state}"}} {n}')
    lines += ["# HELP objectworld_jobs Jobs by state.", "# TYPE objectworld_jobs gauge"]
    for state, n in sorted(ctx.jobs.count_by_state().items()):
        lines.append(f'objectworld_jobs{{state="{state}"}} {n}')
    alive = len(ctx.jobs.live_workers(WORKER_ALIVE_S))
    lines += [
        "# HELP objectworld_workers_alive Workers that heart-beat recently.",
        "# TYPE objectworld_workers_alive gauge",
        f"objectworld_workers_alive {alive}",
    ]
    _histogram(
        lines,
        ctx.store.stats,
        "frame_latency",
        "objectworld_frame_latency_seconds",
        "Seconds from a frame's receipt to the end of its processing.",
    )
    _histogram(
        lines,
        ctx.store.stats,
        "job_run",
        "objectworld_job_run_seconds",
        "Seconds a worker spent running one job.",
    )
    return lines


def _usage_lines(ctx: AppContext) -> list[str]:
    """Bytes per collection (GridFS: ``fs.files``, ``fs.chunks``)."""
    lines = [
        "# HELP objectworld_collection_bytes Data bytes per collection (GridFS: fs.*).",
        "# TYPE objectworld_collection_bytes gauge",
    ]
    for name, u in collection_bytes(ctx.store.db).items():
        lines.append(f'objectworld_collection_bytes{{collection="{name}"}} {u["bytes"]}')
    return lines


@router.get("/metrics", response_class=PlainTextResponse, responses={401: {}})
def metrics(
    ctx: ContextDep, authorization: Annotated[str | None, Header()] = None
) -> PlainTextResponse:
    """Prometheus text format: frames, jobs by state, latency histograms (read from the
    database at most every METRICS_CACHE_S), HTTP requests of this process."""
    _authorized(ctx, authorization)
    lines = [
        "# HELP objectworld_frames_received_total Frames accepted by this API process.",
        "# TYPE objectworld_frames_received_total counter",
        f"objectworld_frames_received_total {ctx.ingest.accepted_total}",
        *_cached(ctx, "database", METRICS_CACHE_S, _database_lines),
        *_cached(ctx, "usage", USAGE_CACHE_S, _usage_lines),
    ]
    lines += [
        "# HELP objectworld_http_requests_total HTTP requests served by this process.",
        "# TYPE objectworld_http_requests_total counter",
    ]
    counts = dict(ctx.metrics.count)
    for (method, route, status), n in sorted(counts.items()):
        labels = f'method="{method}",route="{route}",status="{status}"'
        lines.append(f"objectworld_http_requests_total{{{labels}}} {n}")
    lines += [
        "# HELP objectworld_http_request_seconds_total Seconds spent serving HTTP requests.",
        "# TYPE objectworld_http_request_seconds_total counter",
    ]
    for (method, route, status), s in sorted(dict(ctx.metrics.seconds).items()):
        labels = f'method="{method}",route="{route}",status="{status}"'
        lines.append(f"objectworld_http_request_seconds_total{{{labels}}} {s:.6f}")
    return PlainTextResponse("\n".join(lines) + "\n", media_type="text/plain; version=0.0.4")
