"""Indexes of the discovered world: segments, planes, edges, instances, classes, regions."""

from __future__ import annotations

from typing import Any

from pymongo import ASCENDING, DESCENDING, IndexModel
from pymongo.database import Database

from migrations.runner import create_indexes

DESCRIPTION = "indexes for segments, planes, edges, instances, classes, regions, icp cache"

INDEXES: dict[str, list[IndexModel]] = {
    "segments": [
        IndexModel([("frame_id", ASCENDING), ("index", ASCENDING)]),
        IndexModel([("instance_id", ASCENDING), ("stamp", ASCENDING)]),
        IndexModel([("class_id", ASCENDING), ("stamp", ASCENDING)]),
        IndexModel([("map_id", ASCENDING), ("stamp", ASCENDING)]),
        IndexModel([("map_id", ASCENDING), ("dims.height", ASCENDING)]),
        IndexModel([("class_id", ASCENDING), ("pixel_count", DESCENDING)]),
    ],
    "planes": [IndexModel([("map_id", ASCENDING), ("merged_into", ASCENDING)])],
    "edges": [IndexModel([("map_id", ASCENDING)])],
    "instances": [
        IndexModel([("map_id", ASCENDING), ("alias_of", ASCENDING)]),
        IndexModel([("class_id", ASCENDING), ("alias_of", ASCENDING)]),
        IndexModel([("alias_of", ASCENDING)]),
    ],
    "classes": [IndexModel([("alias_of", ASCENDING)])],
    "regions": [IndexModel([("map_id", ASCENDING)])],
}


def up(db: Database[dict[str, Any]]) -> None:
    create_indexes(db, INDEXES)
