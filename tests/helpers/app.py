"""An API under test on a given database, with one key per role."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from fastapi.testclient import TestClient

from api.deps import AppContext
from api.main import build_context, create_app
from models.keys import Role
from service.bootstrap import prepare_database
from service.settings import Settings


@dataclass
class ApiHarness:
    http: TestClient
    ctx: AppContext
    keys: dict[str, str]

    def headers(self, role: str) -> dict[str, str]:
        return {"X-API-Key": self.keys[role]}


def make_harness(db: Any, settings: Settings) -> ApiHarness:
    prepare_database(db, settings)
    ctx = build_context(settings, db)
    keys = {role.value: ctx.store.keys.create(role, name=role.value)[0] for role in Role}
    app = create_app(settings, context=ctx)
    return ApiHarness(TestClient(app, raise_server_exceptions=False), ctx, keys)


def process_all(harness: ApiHarness) -> int:
    """Run queued jobs with an in-process worker until none is due; returns how many ran
    (a job that deferred itself to an earlier frame is not counted until it runs)."""
    from service.queue.retry import RetryPolicy
    from worker.jobs import build_registry
    from worker.main import Worker

    worker = Worker(harness.ctx.store, harness.ctx.jobs, build_registry(), policy=RetryPolicy())
    while worker.run_one():
        pass
    return worker.processed
