"""Indexes for frames, jobs, workers, API keys and blobs."""

from __future__ import annotations

from typing import Any

from pymongo import ASCENDING, DESCENDING, IndexModel
from pymongo.database import Database

from migrations.runner import create_indexes

DESCRIPTION = "indexes for frames, jobs, workers, api keys"

INDEXES: dict[str, list[IndexModel]] = {
    "frames": [
        IndexModel([("map_id", ASCENDING), ("stamp", ASCENDING)]),
        IndexModel([("robot_id", ASCENDING), ("stamp", ASCENDING)]),
        IndexModel([("state", ASCENDING), ("received_at", ASCENDING)]),
        IndexModel([("job_id", ASCENDING)]),
    ],
    "jobs": [
        # the claim: queued and due, by priority then age
        IndexModel([("state", ASCENDING), ("priority", DESCENDING), ("created_at", ASCENDING)]),
        IndexModel([("state", ASCENDING), ("lease_expires_at", ASCENDING)]),
        IndexModel([("kind", ASCENDING), ("state", ASCENDING)]),
    ],
    "workers": [IndexModel([("heartbeat_at", ASCENDING)])],
    "api_keys": [IndexModel([("hash", ASCENDING)], unique=True)],
}


def up(db: Database[dict[str, Any]]) -> None:
    create_indexes(db, INDEXES)
