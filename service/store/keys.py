"""API keys, stored as SHA-256 hashes.

Keys are 256-bit random tokens, so a fast unsalted hash is enough: there is nothing to
brute-force, and a lookup is one indexed ``find_one`` on the hash.
"""

from __future__ import annotations

import hashlib
import secrets
from datetime import datetime
from typing import Any

from pydantic import BaseModel, ConfigDict, Field
from pymongo.database import Database

from models.clock import new_id, ts, utcnow
from models.keys import ApiKeyPublic, Role
from service.store.util import encode

KEY_PREFIX = "ow_"


def hash_key(plaintext: str) -> str:
    return hashlib.sha256(plaintext.encode("utf-8")).hexdigest()


class ApiKeyDoc(BaseModel):
    model_config = ConfigDict(populate_by_name=True)

    id: str = Field(alias="_id")
    hash: str
    role: Role
    name: str = ""
    robot_id: str | None = None
    created_at: datetime
    revoked_at: datetime | None = None

    def allows(self, *roles: Role) -> bool:
        return self.revoked_at is None and (self.role in roles or self.role == Role.ADMIN)

    def to_public(self) -> ApiKeyPublic:
        return ApiKeyPublic(
            key_id=self.id,
            role=self.role,
            name=self.name,
            robot_id=self.robot_id,
            created_at=self.created_at,
            revoked_at=self.revoked_at,
        )


class ApiKeyRepository:
    def __init__(self, db: Database[dict[str, Any]]) -> None:
        self._col = db["api_keys"]

    def create(
        self, role: Role, *, name: str = "", robot_id: str | None = None
    ) -> tuple[str, ApiKeyDoc]:
        """A new random key; returns (plaintext, stored doc). The plaintext is not stored."""
        plaintext = KEY_PREFIX + secrets.token_urlsafe(32)
        doc = ApiKeyDoc(
            _id=new_id("k"),
            hash=hash_key(plaintext),
            role=role,
            name=name,
            robot_id=robot_id,
            created_at=utcnow(),
        )
        self._col.insert_one(encode(doc.model_dump(by_alias=True, mode="python")))
        return plaintext, doc

    def ensure(self, plaintext: str, role: Role, *, name: str, key_id: str) -> ApiKeyDoc:
        """Idempotently register a known key (the bootstrap admin key from settings)."""
        digest = hash_key(plaintext)
        self._col.update_one(
            {"_id": key_id},
            {
                "$set": {"hash": digest, "role": role.value, "name": name, "revoked_at": None},
                "$setOnInsert": {"created_at": ts(utcnow()), "robot_id": None},
            },
            upsert=True,
        )
        found = self.lookup(plaintext)
        assert found is not None
        return found

    def lookup(self, plaintext: str) -> ApiKeyDoc | None:
        raw = self._col.find_one({"hash": hash_key(plaintext)})
        return ApiKeyDoc.model_validate(raw) if raw else None

    def list_all(self) -> list[ApiKeyDoc]:
        return [ApiKeyDoc.model_validate(raw) for raw in self._col.find().sort("_id", 1)]

    def revoke(self, key_id: str) -> bool:
        result = self._col.update_one(
            {"_id": key_id, "revoked_at": None}, {"$set": {"revoked_at": ts(utcnow())}}
        )
        return result.modified_count == 1
