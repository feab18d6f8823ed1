"""Request dependencies in one place, as ``Annotated`` aliases: StoreDep, SettingsDep,
JobsDep, IngestDep and the role guards Robot, Operator, Admin."""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field
from typing import Annotated

from fastapi import Depends, Request, Security
from fastapi.security import APIKeyHeader

from api.errors import ApiError
from api.metrics import RequestMetrics
from models.keys import Role
from service.ingest import IngestService
from service.queries import WorldQueries
from service.queue.manager import JobManager
from service.settings import Settings
from service.store import Store
from service.store.keys import ApiKeyDoc

API_KEY_HEADER = "X-API-Key"
#: A looked-up key is trusted this long before the database is asked again (revocation delay).
KEY_CACHE_TTL_S = 5.0


class KeyCache:
    def __init__(self, ttl_s: float = KEY_CACHE_TTL_S) -> None:
        self.ttl_s = ttl_s
        self._entries: dict[str, tuple[float, ApiKeyDoc | None]] = {}
        self._lock = threading.Lock()

    def lookup(self, store: Store, plaintext: str) -> ApiKeyDoc | None:
        now = time.monotonic()
        with self._lock:
            hit = self._entries.get(plaintext)
        if hit is not None and now - hit[0] < self.ttl_s:
            return hit[1]
        doc = store.keys.lookup(plaintext)
        with self._lock:
            if len(self._entries) > 10_000:
                self._entries.clear()
            self._entries[plaintext] = (now, doc)
        return doc

    def clear(self) -> None:
        with self._lock:
            self._entries.clear()


@dataclass
class AppContext:
    """Per-process state built in the lifespan (never at import)."""

    settings: Settings
    store: Store
    jobs: JobManager
    ingest: IngestService
    world: WorldQueries
    metrics: RequestMetrics = field(default_factory=RequestMetrics)
    keys: KeyCache = field(default_factory=KeyCache)


def get_context(request: Request) -> AppContext:
    ctx: AppContext | None = getattr(request.app.state, "ctx", None)
    if ctx is None:
        raise ApiError(503, "service is starting", code="unavailable")
    return ctx


ContextDep = Annotated[AppContext, Depends(get_context)]


def get_store(ctx: ContextDep) -> Store:
    return ctx.store


def get_settings(ctx: ContextDep) -> Settings:
    return ctx.settings


def get_jobs(ctx: ContextDep) -> JobManager:
    return ctx.jobs


def get_ingest(ctx: ContextDep) -> IngestService:
    return ctx.ingest


def get_world(ctx: ContextDep) -> WorldQueries:
    return ctx.world.current()


StoreDep = Annotated[Store, Depends(get_store)]
SettingsDep = Annotated[Settings, Depends(get_settings)]
JobsDep = Annotated[JobManager, Depends(get_jobs)]
IngestDep = Annotated[IngestService, Depends(get_ingest)]
WorldDep = Annotated[WorldQueries, Depends(get_world)]

_header = APIKeyHeader(name=API_KEY_HEADER, auto_error=False, description="API key")


def current_key(ctx: ContextDep, api_key: Annotated[str | None, Security(_header)]) -> ApiKeyDoc:
    if not api_key:
        raise ApiError(401, f"missing {API_KEY_HEADER} header", field=API_KEY_HEADER)
    doc = ctx.keys.lookup(ctx.store, api_key)
    if doc is None or doc.revoked_at is not None:
        raise ApiError(401, "unknown or revoked API key", field=API_KEY_HEADER)
    return doc


KeyDep = Annotated[ApiKeyDoc, Depends(current_key)]


def require(*roles: Role):  # noqa: ANN201 - FastAPI dependency factory
    """Dependency admitting keys with one of ``roles`` (admin is always admitted)."""
    names = "/".join(r.value for r in roles) or "admin"

    def guard(key: KeyDep) -> ApiKeyDoc:
        if not key.allows(*roles):
            raise ApiError(403, f"role {key.role.value} may not do this (needs {names})")
        return key

    return guard


Robot = Annotated[ApiKeyDoc, Depends(require(Role.ROBOT))]
Operator = Annotated[ApiKeyDoc, Depends(require(Role.OPERATOR))]
Admin = Annotated[ApiKeyDoc, Depends(require())]
#: operators, and robots (which may read what they posted: checked by the route)
RobotOrOperator = Annotated[ApiKeyDoc, Depends(require(Role.ROBOT, Role.OPERATOR))]
