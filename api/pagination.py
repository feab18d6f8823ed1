"""Cursor paging shared by list endpoints: ``limit`` and an opaque ``cursor`` (the last id)."""

from __future__ import annotations

from typing import Annotated

from fastapi import Query

MAX_LIMIT = 500

LimitQuery = Annotated[int, Query(ge=1, le=MAX_LIMIT, description="page size")]
CursorQuery = Annotated[
    str | None, Query(max_length=200, description="next_cursor of the previous page")
]


def next_cursor(ids: list[str], limit: int) -> str | None:
    """The cursor of the next page, or None when this page is the last."""
    return ids[-1] if len(ids) == limit and ids else None
