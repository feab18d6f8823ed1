"""``/v1/classes``: discovered classes (objects that look alike)."""

from __future__ import annotations

from fastapi import APIRouter

from api.deps import Operator, WorldDep
from api.pagination import IntCursorQuery, LimitQuery, int_cursor
from api.routes.objects_common import add_object_routes
from models.common import Page
from models.world import ClassPublic

router = APIRouter(prefix="/v1/classes", tags=["classes"])


@router.get("", response_model=Page[ClassPublic])
def list_classes(
    world: WorldDep, _: Operator, limit: LimitQuery = 50, cursor: IntCursorQuery = None
) -> Page[ClassPublic]:
    """Live classes with their instances and exemplar segments."""
    found = world.classes(limit=limit, after=int_cursor(cursor))
    nxt = str(found[-1].class_id) if found and len(found) == limit else None
    return Page[ClassPublic](data=found, count=len(found), next_cursor=nxt)


add_object_routes(router, "class", ClassPublic, lambda world, i: world.class_(i))
