"""Clock and id helpers every layer may use: aware UTC times, the float seconds the
database stores them as, and random string ids.

Times are stored as float seconds since the epoch (UTC), not BSON dates: nx-27017 0.8.1
stores a datetime written by ``$set``/``$max`` as a string (tests/service/
test_backend_compat.py), which breaks range queries; floats sort and compare alike on every
backend. Repositories convert at their boundary."""

from __future__ import annotations

import secrets
from datetime import UTC, datetime


def utcnow() -> datetime:
    """Aware UTC now."""
    return datetime.now(UTC)


def as_utc(value: datetime) -> datetime:
    """Aware UTC datetime; naive values are taken as UTC."""
    return value.replace(tzinfo=UTC) if value.tzinfo is None else value.astimezone(UTC)


def ts(value: datetime) -> float:
    """Aware (or UTC-naive) datetime -> float seconds since the epoch."""
    return as_utc(value).timestamp()


def from_ts(value: float | datetime) -> datetime:
    """Stored time (float seconds, or a datetime from older data) -> aware UTC datetime."""
    if isinstance(value, datetime):
        return as_utc(value)
    return datetime.fromtimestamp(float(value), tz=UTC)


def from_optional_ts(value: float | datetime | None) -> datetime | None:
    """``from_ts`` of a time that may be unset (None, or 0 in older documents)."""
    return from_ts(value) if value else None


def new_id(prefix: str) -> str:
    """A random string id such as ``f_3f9c...`` (96 random bits)."""
    return f"{prefix}_{secrets.token_hex(12)}"
