"""``/v1/schedules`` (admin): cron-like schedules of recluster and sweep jobs, fired by
``objectworld scheduler`` (one firing per slot however many schedulers run)."""

from __future__ import annotations

import time
from typing import Any

from fastapi import APIRouter, Response, status

from api.deps import Admin, StoreDep
from api.pagination import IntCursorQuery, LimitQuery, int_cursor, next_cursor
from api.routes.objects_common import IdPath
from models.common import ErrorResponse, Page
from models.schedules import ScheduleDoc, ScheduleIn, SchedulePatch, SchedulePublic
from service.batch import scheduled_request
from service.cron import CronError, next_run
from service.errors import NotFound, ValidationFailed
from service.store import Store

router = APIRouter(prefix="/v1/schedules", tags=["schedules"])
_ERRORS: dict[int | str, dict[str, Any]] = {
    s: {"model": ErrorResponse} for s in (401, 403, 404, 422)
}


def _first_run(cron: str | None, interval_s: float | None) -> float:
    try:
        return next_run(cron, interval_s, time.time())
    except CronError as exc:
        raise ValidationFailed(str(exc), field="cron" if cron else "interval_s") from exc


def _get(store: Store, schedule_id: int) -> ScheduleDoc:
    doc = store.schedules.get(schedule_id)
    if doc is None:
        raise NotFound(f"schedule {schedule_id} not found", field="schedule_id")
    return doc


@router.post(
    "", response_model=SchedulePublic, status_code=status.HTTP_201_CREATED, responses=_ERRORS
)
def create_schedule(body: ScheduleIn, store: StoreDep, _: Admin) -> SchedulePublic:
    scheduled_request(body.kind, body.params)
    fields = {
        "name": body.name,
        "kind": body.kind,
        "params": body.params,
        "cron": body.cron or "",
        "interval_s": body.interval_s or 0.0,
        "enabled": 1 if body.enabled else 0,
        "next_run_at": _first_run(body.cron, body.interval_s),
    }
    return _get(store, store.schedules.create(fields)).to_public()


@router.get("", response_model=Page[SchedulePublic], responses=_ERRORS)
def list_schedules(
    store: StoreDep, _: Admin, limit: LimitQuery = 50, cursor: IntCursorQuery = None
) -> Page[SchedulePublic]:
    docs = store.schedules.page(limit=limit, after=int_cursor(cursor))
    return Page[SchedulePublic](
        data=[d.to_public() for d in docs],
        count=len(docs),
        next_cursor=next_cursor([str(d.id) for d in docs], limit),
    )


@router.get("/{schedule_id}", response_model=SchedulePublic, responses=_ERRORS)
def get_schedule(schedule_id: IdPath, store: StoreDep, _: Admin) -> SchedulePublic:
    return _get(store, schedule_id).to_public()


@router.patch("/{schedule_id}", response_model=SchedulePublic, responses=_ERRORS)
def patch_schedule(
    schedule_id: IdPath, body: SchedulePatch, store: StoreDep, _: Admin
) -> SchedulePublic:
    """Change a schedule; a new cron or interval moves its next run."""
    doc = _get(store, schedule_id)
    fields: dict[str, Any] = {}
    if body.name is not None:
        fields["name"] = body.name
    if body.params is not None:
        scheduled_request(doc.kind, body.params)
        fields["params"] = body.params
    if body.cron is not None or body.interval_s is not None:
        if body.cron is not None and body.interval_s is not None:
            raise ValidationFailed("give cron or interval_s, not both", field="cron")
        fields["cron"] = body.cron or ""
        fields["interval_s"] = body.interval_s or 0.0
        fields["next_run_at"] = _first_run(body.cron, body.interval_s)
    if body.enabled is not None:
        fields["enabled"] = 1 if body.enabled else 0
    if fields:
        store.schedules.update(schedule_id, fields)
    return _get(store, schedule_id).to_public()


@router.delete("/{schedule_id}", status_code=status.HTTP_204_NO_CONTENT, responses=_ERRORS)
def delete_schedule(schedule_id: IdPath, store: StoreDep, _: Admin) -> Response:
    if not store.schedules.delete(schedule_id):
        raise NotFound(f"schedule {schedule_id} not found", field="schedule_id")
    return Response(status_code=status.HTTP_204_NO_CONTENT)
