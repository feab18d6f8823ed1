"""Cursor paging shared by list endpoints: ``limit`` and a ``cursor`` (the last item's key).

Each kind of cursor has a pattern in the schema, and any string matching it is a cursor
the API accepts (the page after that key), so the schema says what the validation
requires; an empty cursor is the first page."""

from __future__ import annotations

from typing import Annotated

from fastapi import Query

from service.errors import ValidationFailed

MAX_LIMIT = 500

LimitQuery = Annotated[int, Query(ge=1, le=MAX_LIMIT, description="page size")]
#: string ids (jobs, labels): the last id of the previous page
CursorQuery = Annotated[
    str | None, Query(max_length=200, description="next_cursor of the previous page")
]
#: integer ids (classes, instances, clusterings, schedules): at most 18 digits, below 2**63
IntCursorQuery = Annotated[
    str | None,
    Query(pattern=r"^[0-9]{0,18}$", description="next_cursor of the previous page"),
]
#: time-ordered pages (histories): "<epoch seconds>|<segment id>"
STAMP_CURSOR_PATTERN = r"^([0-9]{1,11}(\.[0-9]{1,9})?\|[^|]{1,200})?$"
StampCursorQuery = Annotated[
    str | None,
    Query(pattern=STAMP_CURSOR_PATTERN, description="next_cursor of the previous page"),
]


def int_cursor(cursor: str | None) -> int | None:
    """An ``IntCursorQuery`` as the id to page after (None: the first page)."""
    if not cursor:
        return None
    if not cursor.isdigit() or len(cursor) > 18:  # the Query pattern checked this already
        raise ValidationFailed("cursor: at most 18 digits", field="cursor")
    return int(cursor)


def stamp_cursor(cursor: str | None) -> tuple[float, str] | None:
    """A ``StampCursorQuery`` as (stamp, id) to page after (None: the first page)."""
    if not cursor:
        return None
    stamp, _, key = cursor.partition("|")
    try:
        return float(stamp), key
    except ValueError as exc:
        raise ValidationFailed("cursor: <epoch seconds>|<id>", field="cursor") from exc


def stamp_next_cursor(stamp: float, key: str) -> str:
    """The cursor after an item at ``stamp`` (epoch seconds) with ``key``."""
    return f"{stamp:.6f}|{key}"


def next_cursor(ids: list[str], limit: int) -> str | None:
    """The cursor of the next page, or None when this page is the last."""
    return ids[-1] if len(ids) == limit and ids else None
