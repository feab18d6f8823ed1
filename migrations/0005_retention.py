"""Retention: the index the ``compact`` job finds frames whose images are due by."""

from __future__ import annotations

from typing import Any

from pymongo import ASCENDING, IndexModel
from pymongo.database import Database

from migrations.runner import create_indexes

DESCRIPTION = "frames.images_until (images of skipped frames dropped after a TTL)"

INDEXES: dict[str, list[IndexModel]] = {"frames": [IndexModel([("images_until", ASCENDING)])]}


def up(db: Database[dict[str, Any]]) -> None:
    create_indexes(db, INDEXES)
