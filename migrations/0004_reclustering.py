"""Batch reclustering: graph slot 1 (segments ``*_1`` fields, ``instances_1``,
``classes_1``), clustering versions, parameter sets, labels and schedules.

Single-field indexes serve nx-27017 (see 0003), the compound ones a real MongoDB.
"""

from __future__ import annotations

from typing import Any

from pymongo import ASCENDING, DESCENDING, IndexModel
from pymongo.database import Database

from migrations.runner import create_indexes

DESCRIPTION = "graph slot 1, clusterings, parameter sets, labels, schedules"


def _single(*fields: str) -> list[IndexModel]:
    return [IndexModel([(f, ASCENDING)]) for f in fields]


INDEXES: dict[str, list[IndexModel]] = {
    "segments": [
        *_single("instance_id_1", "class_id_1", "map_id"),
        IndexModel([("instance_id_1", ASCENDING), ("stamp", ASCENDING)]),
        IndexModel([("class_id_1", ASCENDING), ("stamp", ASCENDING)]),
        IndexModel([("class_id_1", ASCENDING), ("pixel_count", DESCENDING)]),
    ],
    "instances_1": [
        *_single("map_id", "class_id", "alias_of", "seq"),
        IndexModel([("map_id", ASCENDING), ("alias_of", ASCENDING)]),
        IndexModel([("class_id", ASCENDING), ("alias_of", ASCENDING)]),
    ],
    "classes_1": _single("alias_of", "seq"),
    "clusterings": _single("map_id", "state", "seq"),
    "parameter_sets": _single("map_id", "seq"),
    "labels": _single("map_id"),
    "schedules": _single("next_run_at", "seq"),
}


def up(db: Database[dict[str, Any]]) -> None:
    create_indexes(db, INDEXES)
