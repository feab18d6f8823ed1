"""What the instance and class routers share: id paths, time parameters, and the
one/last-seen/history routes, added to each router by ``add_object_routes``."""

from __future__ import annotations

from collections.abc import Callable
from datetime import datetime
from typing import Annotated, Any

from fastapi import APIRouter, Path, Query

from api.deps import Operator, WorldDep
from api.pagination import LimitQuery, StampCursorQuery, stamp_cursor, stamp_next_cursor
from models.common import ErrorResponse, Page
from models.frames import parse_stamp
from models.world import LastSeen, Sighting
from service.errors import ValidationFailed
from service.queries import WorldQueries

ERRORS: dict[int | str, dict[str, Any]] = {
    s: {"model": ErrorResponse} for s in (401, 403, 404, 422)
}
IdPath = Annotated[int, Path(ge=1, le=2**53)]
FromQuery = Annotated[str | None, Query(alias="from", description="RFC 3339 or epoch seconds")]
ToQuery = Annotated[str | None, Query(description="RFC 3339 or epoch seconds")]


def parse_time(value: str | None, field: str) -> datetime | None:
    """An RFC 3339 or epoch-seconds query value; empty, as absent (the schema allows it)."""
    if not value:
        return None
    try:
        number: float | None = float(value)
    except ValueError:
        number = None
    try:
        return parse_stamp(number if number is not None else value)
    except ValueError as exc:
        raise ValidationFailed(f"{field}: {exc}", field=field) from exc


def add_object_routes(
    router: APIRouter,
    kind: str,
    model: type[Any],
    get_one: Callable[[WorldQueries, int], Any],
) -> None:
    """GET /{id}, /{id}/last-seen and /{id}/history for ``kind`` ("instance" | "class")."""

    @router.get("/{obj_id}", response_model=model, responses=ERRORS, name=f"get_{kind}")
    def get(obj_id: IdPath, world: WorldDep, _: Operator) -> Any:
        """One object; an alias answers with the surviving id and ``resolved_from``."""
        return get_one(world, obj_id)

    @router.get(
        "/{obj_id}/last-seen", response_model=LastSeen, responses=ERRORS, name=f"{kind}_last_seen"
    )
    def last_seen(obj_id: IdPath, world: WorldDep, _: Operator) -> LastSeen:
        """Stamp, map, position, supporting plane, region, frame and segment of the latest
        sighting."""
        return world.last_seen(kind, obj_id)

    @router.get(
        "/{obj_id}/history", response_model=Page[Sighting], responses=ERRORS, name=f"{kind}_history"
    )
    def history(
        obj_id: IdPath,
        world: WorldDep,
        _: Operator,
        from_: FromQuery = None,
        to: ToQuery = None,
        limit: LimitQuery = 100,
        cursor: StampCursorQuery = None,
    ) -> Page[Sighting]:
        """Time-ordered sightings, optionally between ``from`` and ``to``."""
        _resolved, found = world.history(
            kind,
            obj_id,
            start=parse_time(from_, "from"),
            end=parse_time(to, "to"),
            limit=limit,
            after=stamp_cursor(cursor),
        )
        last = found[-1] if found else None
        nxt = (
            stamp_next_cursor(last.stamp.timestamp(), last.segment_id)
            if last and len(found) == limit
            else None
        )
        return Page[Sighting](data=found, count=len(found), next_cursor=nxt)
