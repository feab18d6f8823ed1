"""``/v1/admin``: API keys (admin role)."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter

from api.deps import Admin, ContextDep, StoreDep
from models.common import ErrorResponse, Page
from models.keys import ApiKeyCreated, ApiKeyIn, ApiKeyPublic, Role
from service.errors import NotFound, ValidationFailed

router = APIRouter(prefix="/v1/admin", tags=["admin"])
_ERRORS: dict[int | str, dict[str, Any]] = {
    s: {"model": ErrorResponse} for s in (401, 403, 404, 422)
}


@router.post("/keys", status_code=201, response_model=ApiKeyCreated, responses=_ERRORS)
def create_key(body: ApiKeyIn, store: StoreDep, _: Admin) -> ApiKeyCreated:
    """Create a key; the plaintext is in this answer only (the store keeps its hash)."""
    if body.robot_id is not None and body.role != Role.ROBOT:
        raise ValidationFailed("robot_id applies to robot keys only", field="robot_id")
    plaintext, doc = store.keys.create(body.role, name=body.name, robot_id=body.robot_id)
    return ApiKeyCreated(api_key=plaintext, **doc.to_public().model_dump())


@router.get("/keys", response_model=Page[ApiKeyPublic])
def list_keys(store: StoreDep, _: Admin) -> Page[ApiKeyPublic]:
    docs = store.keys.list_all()
    return Page[ApiKeyPublic](data=[d.to_public() for d in docs], count=len(docs))


@router.delete("/keys/{key_id}", status_code=204, responses=_ERRORS)
def revoke_key(key_id: str, store: StoreDep, ctx: ContextDep, _: Admin) -> None:
    """Revoke a key (effective within the key cache's TTL in other API processes)."""
    if not store.keys.revoke(key_id):
        raise NotFound(f"active key {key_id!r} not found", field="key_id")
    ctx.keys.clear()
