"""``/v1/instances``: discovered instances (one physical object at one place)."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query

from api.deps import Operator, WorldDep
from api.pagination import IntCursorQuery, LimitQuery, int_cursor
from api.routes.objects_common import add_object_routes
from models.common import ErrorResponse, Page
from models.world import InstancePublic

router = APIRouter(prefix="/v1/instances", tags=["instances"])


@router.get("", response_model=Page[InstancePublic], responses={404: {"model": ErrorResponse}})
def list_instances(
    world: WorldDep,
    _: Operator,
    map_id: Annotated[str | None, Query(max_length=128)] = None,
    class_id: Annotated[int | None, Query(ge=1, le=2**53)] = None,
    limit: LimitQuery = 50,
    cursor: IntCursorQuery = None,
) -> Page[InstancePublic]:
    """Live instances, optionally of one map or class."""
    found = world.instances(map_id=map_id, class_id=class_id, limit=limit, after=int_cursor(cursor))
    nxt = str(found[-1].instance_id) if found and len(found) == limit else None
    return Page[InstancePublic](data=found, count=len(found), next_cursor=nxt)


add_object_routes(router, "instance", InstancePublic, lambda world, i: world.instance(i))
