"""The index the ``compact`` job finds old processed frames by, for the days-to-keep policy
of their raw images (``OBJECTWORLD_PROCESSED_IMAGES_KEEP_DAYS``, issue 23)."""

from __future__ import annotations

from typing import Any

from pymongo import ASCENDING, IndexModel
from pymongo.database import Database

from migrations.runner import create_indexes

DESCRIPTION = "frames by (state, received_at): processed frames' images kept a number of days"

INDEXES: dict[str, list[IndexModel]] = {
    "frames": [IndexModel([("state", ASCENDING), ("received_at", ASCENDING)])]
}


def up(db: Database[dict[str, Any]]) -> None:
    create_indexes(db, INDEXES)
