"""The FastAPI application factory (``uvicorn --factory api.main:create_app``)."""

from __future__ import annotations

import contextlib
from collections.abc import AsyncIterator
from pathlib import Path
from typing import Any

from fastapi import FastAPI
from fastapi_offline import FastAPIOffline

from api.deps import AppContext
from api.errors import install_error_handlers
from api.metrics import RequestMetrics
from api.middleware import BodyLimitMiddleware, MetricsMiddleware, SameOriginMiddleware
from api.routes import (
    admin,
    classes,
    clusterings,
    frames,
    health,
    instances,
    jobs,
    labels,
    maps,
    me,
    schedules,
    segments,
    ui,
)
from models.common import ErrorResponse
from service.bootstrap import prepare_database
from service.db import open_database
from service.ingest import IngestService
from service.queries import WorldQueries
from service.queue.manager import JobManager
from service.settings import Settings, load_settings
from service.store import Store

VERSION = "0.1.0"


def build_context(
    settings: Settings,
    db: Any,
    metrics: RequestMetrics | None = None,
    blob_dir: Path | None = None,
) -> AppContext:
    """Repositories, queue and ingest service over one database (``blob_dir``: where blobs
    are files; by default ``settings.blob_dir``)."""
    store = Store(db, blob_dir=blob_dir or settings.blob_dir)
    jobs_manager = JobManager(
        db, lease_s=settings.job_lease_s, default_max_attempts=settings.job_max_attempts
    )
    return AppContext(
        settings=settings,
        store=store,
        jobs=jobs_manager,
        ingest=IngestService(store, jobs_manager, settings),
        world=WorldQueries(store),
        metrics=metrics or RequestMetrics(),
    )


#: what any keyed route may answer besides its own (the error format of every one):
#: a missing or wrong key, a role that may not, invalid input, a database away
COMMON_ERRORS: dict[int | str, dict[str, Any]] = {
    status: {"model": ErrorResponse, "description": text}
    for status, text in (
        (401, "no key, or an unknown or revoked one"),
        (403, "the key's role may not do this"),
        (422, "invalid input; the field is named"),
        (503, "the database does not answer (Retry-After) or the service is starting"),
    )
}


#: what an operation with a request body answers when the body cannot be parsed
UNREADABLE_BODY_SCHEMA: dict[str, Any] = {
    "description": "the body cannot be parsed (not JSON, a broken multipart body)",
    "content": {"application/json": {"schema": {"$ref": "#/components/schemas/ErrorResponse"}}},
}


def create_app(settings: Settings | None = None, *, context: AppContext | None = None) -> FastAPI:
    """Build the app. With ``context`` (tests) it uses that database as is; otherwise the
    lifespan connects per ``settings``, applies migrations and bootstraps the admin key."""
    if settings is None:
        settings = context.settings if context is not None else load_settings()
    metrics = context.metrics if context is not None else RequestMetrics()

    @contextlib.asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        if context is not None:
            app.state.ctx = context
            yield
            return
        with open_database(settings, appname="objectworld-api") as conn:
            prepare_database(conn.db, settings)
            app.state.ctx = build_context(settings, conn.db, metrics, settings.blob_files_dir)
            yield
            app.state.ctx = None

    # /docs and /redoc from assets in the package (fastapi-offline), not a CDN
    app = FastAPIOffline(
        title="objectworld",
        version=VERSION,
        description=(
            "Persistent world model that discovers objects from a robot's localized RGB-D "
            "frames. Authenticate with the `X-API-Key` header."
        ),
        lifespan=lifespan,
    )
    install_error_handlers(app)
    app.add_middleware(BodyLimitMiddleware, max_bytes=settings.max_body_bytes)
    app.add_middleware(SameOriginMiddleware)
    app.add_middleware(MetricsMiddleware, metrics=metrics)
    for module in (frames, segments, instances, classes, maps, clusterings, labels, jobs,
                   schedules, admin, me):  # fmt: skip
        app.include_router(module.router, responses=COMMON_ERRORS)
    app.include_router(health.router)  # no key, no body: only what its routes declare
    app.include_router(ui.router)  # the operator page: static files, the key is typed in it
    _finish_schema(app)
    return app


#: OpenAPI links: what an answer's ids lead to, (method, path, status) of the creator ->
#: [(link name, method, path, {parameter: where in the answer})]. A generated client (and
#: schemathesis' stateful phase) follows them from a created resource to what reads it.
LINKS: dict[tuple[str, str, str], list[tuple[str, str, str, dict[str, str]]]] = {
    ("post", "/v1/frames", "202"): [
        (name, method, path, {"frame_id": "$response.body#/frame_id"})
        for name, method, path in (
            ("frame", "get", "/v1/frames/{frame_id}"),
            ("color", "get", "/v1/frames/{frame_id}/color"),
            ("depth", "get", "/v1/frames/{frame_id}/depth"),
            ("segments", "get", "/v1/frames/{frame_id}/segments"),
            ("reprocess", "post", "/v1/frames/{frame_id}/reprocess"),
        )
    ]
    + [("job", "get", "/v1/jobs/{job_id}", {"job_id": "$response.body#/job_id"})],
    ("get", "/v1/frames/{frame_id}/segments", "200"): [
        (name, "get", path, {"segment_id": "$response.body#/data/0/segment_id"})
        for name, path in (
            ("segment", "/v1/segments/{segment_id}"),
            ("crop", "/v1/segments/{segment_id}/crop.png"),
            ("points", "/v1/segments/{segment_id}/points.ply"),
        )
    ],
    ("post", "/v1/maps/{map_id}/recluster", "202"): [
        (name, method, path, {"clustering_id": "$response.body#/clustering_id"})
        for name, method, path in (
            ("clustering", "get", "/v1/clusterings/{clustering_id}"),
            ("activate", "post", "/v1/clusterings/{clustering_id}/activate"),
        )
    ],
    ("post", "/v1/maps/{map_id}/sweep", "202"): [
        (name, method, path, {"parameter_set_id": "$response.body#/parameter_set_id"})
        for name, method, path in (
            ("parameter_set", "get", "/v1/parameter-sets/{parameter_set_id}"),
            ("activate", "post", "/v1/parameter-sets/{parameter_set_id}/activate"),
        )
    ],
    ("post", "/v1/schedules", "201"): [
        (method, method, "/v1/schedules/{schedule_id}",
         {"schedule_id": "$response.body#/schedule_id"})
        for method in ("get", "patch", "delete")
    ],  # fmt: skip
    ("put", "/v1/maps/{map_id}/regions/{name}", "200"): [
        ("delete", "delete", "/v1/maps/{map_id}/regions/{name}",
         {"map_id": "$response.body#/map_id", "name": "$response.body#/name"}),
    ],  # fmt: skip
    ("post", "/v1/admin/keys", "201"): [
        ("revoke", "delete", "/v1/admin/keys/{key_id}", {"key_id": "$response.body#/key_id"}),
    ],
}


def _finish_schema(app: FastAPI) -> None:
    """The schema's last touches: every operation with a request body may answer 400
    (``UNREADABLE_BODY_SCHEMA``), and the creators link to what reads them (``LINKS``)."""
    build = app.openapi

    def openapi() -> dict[str, Any]:
        if app.openapi_schema is None:
            schema = build()
            paths = schema["paths"]
            for operations in paths.values():
                for op in operations.values():
                    if "requestBody" in op:
                        op["responses"].setdefault("400", UNREADABLE_BODY_SCHEMA)
            for (method, path, status), links in LINKS.items():
                answer = paths[path][method]["responses"][status]
                answer["links"] = {
                    name: {"operationId": paths[to][verb]["operationId"], "parameters": params}
                    for name, verb, to, params in links
                }
            app.openapi_schema = schema
        return app.openapi_schema

    app.openapi = openapi  # type: ignore[method-assign]
