"""The ``keyframes`` collection: each robot's last keyframe in each map (pose, intrinsics,
depth grid), what the next frame of that robot is compared with (service/keyframe_rule.py)."""

from __future__ import annotations

from dataclasses import dataclass
from datetime import datetime
from typing import Any

import numpy as np
from pymongo.database import Database
from pymongo.errors import DuplicateKeyError

from models.clock import from_ts, ts
from service.store.frames import decode_depth_grid, encode_depth_grid


@dataclass(frozen=True)
class StoredKeyframe:
    frame_id: str
    stamp: datetime
    pose: np.ndarray  # 4x4, map <- camera
    intrinsics: tuple[float, float, float, float, int, int]  # fx, fy, cx, cy, width, height
    grid: np.ndarray  # uint16 mm


def _key(map_id: str, robot_id: str) -> str:
    return f"{map_id}\n{robot_id}"  # neither id may hold a newline (ClientId)


class KeyframeRepository:
    def __init__(self, db: Database[dict[str, Any]]) -> None:
        self._col = db["keyframes"]

    def last(self, map_id: str, robot_id: str) -> StoredKeyframe | None:
        doc = self._col.find_one({"_id": _key(map_id, robot_id)})
        if doc is None:
            return None
        fx, fy, cx, cy, width, height = doc["intrinsics"]
        grid = decode_depth_grid(doc["grid"])
        assert grid is not None
        return StoredKeyframe(
            frame_id=doc["frame_id"],
            stamp=from_ts(doc["stamp"]),
            pose=np.asarray(doc["pose"], dtype=np.float64).reshape(4, 4),
            intrinsics=(float(fx), float(fy), float(cx), float(cy), int(width), int(height)),
            grid=grid,
        )

    def put(self, map_id: str, robot_id: str, keyframe: StoredKeyframe) -> bool:
        """Record ``keyframe`` as the robot's last unless a later one (by stamp, then frame
        id) is recorded already; True if it was recorded."""
        key = _key(map_id, robot_id)
        current = self._col.find_one({"_id": key}, {"stamp": 1, "frame_id": 1})
        if current and (current["stamp"], current["frame_id"]) > (
            ts(keyframe.stamp),
            keyframe.frame_id,
        ):
            return False
        fields = {
            "frame_id": keyframe.frame_id,
            "stamp": ts(keyframe.stamp),
            "pose": [float(v) for v in np.asarray(keyframe.pose).reshape(-1)],
            "intrinsics": list(keyframe.intrinsics),
            "grid": encode_depth_grid(keyframe.grid),
        }
        if current is None:  # insert, not upsert: nx-27017 0.8.1 drops a filter's _id
            try:
                self._col.insert_one({"_id": key, **fields})
                return True
            except DuplicateKeyError:
                pass  # written meanwhile (the frames of a map decide in turn, but a late one)
        self._col.update_one({"_id": key}, {"$set": fields})
        return True
