"""Shared value types: vectors, quaternions, poses, intrinsics, pages, errors."""

from __future__ import annotations

import math
from collections.abc import Collection, Mapping
from typing import Annotated, Any, Generic, TypeVar

from pydantic import BaseModel, ConfigDict, Field, Strict, model_validator

FiniteFloat = Annotated[float, Strict(), Field(allow_inf_nan=False)]
PositiveFloat = Annotated[float, Strict(), Field(gt=0, allow_inf_nan=False)]
#: a JSON true/false, not "yes", 1 or "on" (the schema says boolean; nothing else passes)
Flag = Annotated[bool, Strict()]

#: Largest accepted deviation of a quaternion's norm from 1 (robots send float32 quaternions).
UNIT_QUATERNION_TOL = 1e-3

#: Identifiers chosen by clients: robots, maps, frames, regions.
ID_PATTERN = r"^[A-Za-z0-9][A-Za-z0-9._:\-]{0,127}$"
#: Region names are for people ("kitchen table", "Küche", "shelf 2/top"): any printable
#: text without control characters or spaces at either end (the route takes the rest of the
#: path, slashes included). Every client shows names as text, never as markup.
NAME_PATTERN = r"^[^\s\x00-\x1f\x7f](?:[^\x00-\x1f\x7f]{0,126}[^\s\x00-\x1f\x7f])?$"
ClientId = Annotated[str, Field(pattern=ID_PATTERN, max_length=128)]


def stored_fields(doc: Mapping[str, Any], names: Collection[str]) -> dict[str, Any]:
    """The fields of a stored document that a model has; those stored as null are left out,
    so that the model's defaults stand for them (the repositories' ``from_mongo``)."""
    return {k: v for k, v in doc.items() if k in names and v is not None}


class StrictModel(BaseModel):
    """Base for wire input: unknown fields and NaN/inf are errors, not silently dropped."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, populate_by_name=True)


class Vec3(StrictModel):
    """A point or vector in metres; stored as a sub-document (nx-27017 has no positional paths)."""

    x: FiniteFloat
    y: FiniteFloat
    z: FiniteFloat

    def as_tuple(self) -> tuple[float, float, float]:
        return (self.x, self.y, self.z)


class Quaternion(StrictModel):
    """Rotation in ROS order (x, y, z, w); must be a unit quaternion within UNIT_QUATERNION_TOL."""

    x: FiniteFloat
    y: FiniteFloat
    z: FiniteFloat
    w: FiniteFloat

    @model_validator(mode="after")
    def _unit(self) -> Quaternion:
        norm = math.sqrt(self.x**2 + self.y**2 + self.z**2 + self.w**2)
        if abs(norm - 1.0) > UNIT_QUATERNION_TOL:
            raise ValueError(f"quaternion must have unit norm, got norm {norm:.6f}")
        return self

    def as_tuple(self) -> tuple[float, float, float, float]:
        return (self.x, self.y, self.z, self.w)


class Pose(StrictModel):
    """map <- camera optical frame: position in metres and orientation (REP 103, z up)."""

    position: Vec3
    orientation: Quaternion


class Intrinsics(StrictModel):
    """Pinhole intrinsics of the depth camera, in pixels, and the image size they belong to."""

    fx: PositiveFloat
    fy: PositiveFloat
    cx: FiniteFloat
    cy: FiniteFloat
    width: Annotated[int, Field(ge=8, le=8192, strict=True)]
    height: Annotated[int, Field(ge=8, le=8192, strict=True)]

    @model_validator(mode="after")
    def _principal_point_inside(self) -> Intrinsics:
        if not (0.0 <= self.cx <= self.width):
            raise ValueError(f"cx={self.cx} must lie within [0, width={self.width}]")
        if not (0.0 <= self.cy <= self.height):
            raise ValueError(f"cy={self.cy} must lie within [0, height={self.height}]")
        return self


class FieldError(BaseModel):
    field: str | None = None
    message: str


class ErrorBody(BaseModel):
    code: str
    message: str
    field: str | None = None
    #: validation errors: every problem of the request, the first one above
    errors: list[FieldError] | None = None


class ErrorResponse(BaseModel):
    """Every error answer: ``{"error": {"code", "message", "field"}}``."""

    error: ErrorBody


T = TypeVar("T")


class Page(BaseModel, Generic[T]):
    """A page of a list endpoint: ``{data, count, next_cursor}``."""

    data: list[T]
    count: int
    next_cursor: str | None = None
