"""Frame ids are scoped per robot: a robot's own ``frame_id`` is unique with its
``robot_id`` (issue 22), so two robots may number their frames alike. Frames stored before
keep their ids; each gets its own id as ``client_frame_id``."""

from __future__ import annotations

from typing import Any

from pymongo import ASCENDING, IndexModel
from pymongo.database import Database

from migrations.runner import create_indexes

DESCRIPTION = "frames.client_frame_id (the robot's own id), unique with robot_id"

INDEXES: dict[str, list[IndexModel]] = {
    "frames": [IndexModel([("robot_id", ASCENDING), ("client_frame_id", ASCENDING)], unique=True)]
}

def up(db: Database[dict[str, Any]]) -> None:
    frames = db["frames"]
    # one update a frame: the embedded server has no update pipelines ($set from _id), and
    # the ids are read first so that the updates do not move the cursor
    ids = [doc["_id"] for doc in frames.find({"client_frame_id": None}, {"_id": 1})]
    for frame_id in ids:
        frames.update_one({"_id": frame_id}, {"$set": {"client_frame_id": frame_id}})
    create_indexes(db, INDEXES)
