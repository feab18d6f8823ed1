"""API keys and roles."""

from __future__ import annotations

from datetime import datetime
from enum import StrEnum

from pydantic import BaseModel, ConfigDict, Field

from models.common import ClientId


class Role(StrEnum):
    ROBOT = "robot"  # ingest frames
    OPERATOR = "operator"  # read, start jobs, labels, regions
    ADMIN = "admin"  # everything, keys, schedules


class ApiKeyIn(BaseModel):
    #: a robot_id binds robot keys only (as the admin route checks)
    model_config = ConfigDict(json_schema_extra={"anyOf": [
        {"properties": {"role": {"const": Role.ROBOT.value}}},
        {"properties": {"robot_id": {"type": "null"}}},
    ]})  # fmt: skip

    role: Role
    name: str = Field(default="", max_length=100)
    robot_id: ClientId | None = Field(
        default=None, description="robot keys only: restrict ingest to this robot_id"
    )


class ApiKeyPublic(BaseModel):
    key_id: str
    role: Role
    name: str
    robot_id: str | None = None
    created_at: datetime
    revoked_at: datetime | None = None


class ApiKeyCreated(ApiKeyPublic):
    """Answer to key creation: the only time the plaintext key is shown."""

    api_key: str
