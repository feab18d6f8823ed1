"""Single-field indexes for every field queried by equality or range.

nx-27017 0.8.1 (the embedded database) uses single-field indexes only: a query on the first
field of a compound index, a ``$in`` on a secondary field, or an ``$or`` scans the whole
collection (measured at 50,000 segments: compound/``$in`` 215 ms, single-field 1.3 ms). The
compound indexes of 0001/0002 serve a real MongoDB; these serve both.
"""

from __future__ import annotations

from typing import Any

from pymongo import ASCENDING, IndexModel
from pymongo.database import Database

from migrations.runner import create_indexes

DESCRIPTION = "single-field indexes (the embedded database uses no compound index)"


def _single(*fields: str) -> list[IndexModel]:
    return [IndexModel([(f, ASCENDING)]) for f in fields]


INDEXES: dict[str, list[IndexModel]] = {
    "segments": _single("frame_id", "instance_id", "class_id", "stamp"),
    "frames": _single("state", "stamp"),
    "jobs": _single("state"),
    "instances": _single("map_id", "class_id", "alias_of", "seq"),
    "classes": _single("seq"),
    "planes": _single("map_id"),
}


def up(db: Database[dict[str, Any]]) -> None:
    create_indexes(db, INDEXES)
