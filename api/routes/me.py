"""``/v1/me``: the key a request is made with (its role), so a client such as the operator
page knows what it may offer before trying."""

from __future__ import annotations

from fastapi import APIRouter

from api.deps import KeyDep
from models.keys import ApiKeyPublic

router = APIRouter(prefix="/v1/me", tags=["admin"])


@router.get("", response_model=ApiKeyPublic)
def whoami(key: KeyDep) -> ApiKeyPublic:
    """The calling key's id, role, name and robot (any role; the plaintext is never shown)."""
    return key.to_public()
