"""The sparse feature map's cells and its disappearance events (Mason 2012, issue 26)."""

from __future__ import annotations

from typing import Any

from pymongo import ASCENDING, IndexModel
from pymongo.database import Database

from migrations.runner import create_indexes

DESCRIPTION = "feature_cells by map; feature_events by map and time, and by cluster"

INDEXES: dict[str, list[IndexModel]] = {
    "feature_cells": [IndexModel([("map_id", ASCENDING)])],
    "feature_events": [
        IndexModel([("map_id", ASCENDING), ("noticed_at", ASCENDING)]),
        IndexModel([("map_id", ASCENDING), ("clusters", ASCENDING)]),
    ],
}


def up(db: Database[dict[str, Any]]) -> None:
    create_indexes(db, INDEXES)
