"""Operations endpoints: ``/healthz`` (alive), ``/readyz`` (database + migrations), ``/metrics``."""

from __future__ import annotations

import hmac
from typing import Annotated

import pymongo
from fastapi import APIRouter, Header
from fastapi.responses import JSONResponse, Response
from prometheus_client import CONTENT_TYPE_LATEST, generate_latest
from pymongo.errors import PyMongoError

from api.deps import AppContext, ContextDep
from api.errors import ApiError

router = APIRouter(tags=["operations"])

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


def _authorized(ctx: AppContext, authorization: str | None) -> None:
    key = ctx.settings.metrics_key
    if key is None:
        return
    given = (authorization or "").removeprefix("Bearer ").strip()
    if not hmac.compare_digest(given.encode(), key.get_secret_value().encode()):
        raise ApiError(401, "GET /metrics needs the metrics key (OBJECTWORLD_METRICS_KEY) "
                       "as a bearer token", field="authorization")  # fmt: skip


@router.get("/metrics", response_class=Response, responses={401: {}})
def metrics(ctx: ContextDep, authorization: Annotated[str | None, Header()] = None) -> Response:
    """Prometheus text format (``api/metrics.py``): this process's CPU, memory, GC and
    per-route latency histograms; frames and jobs by state, workers and the service's
    latency histograms, read from the database at most every few seconds."""
    _authorized(ctx, authorization)
    ctx.metrics.bind(ctx)
    return Response(generate_latest(ctx.metrics.registry), media_type=CONTENT_TYPE_LATEST)
