"""The ``keyframes`` collection: each robot's most recent keyframes in each map (pose,
intrinsics, depth grid, stamp: ``keyframe_rule.View``), what its next frames are compared
with (service/keyframe_rule.py).

A few are kept, not one, so that a frame that arrives after a later one (a robot posting
from several threads) is compared with the keyframe before it in time, not after."""

from __future__ import annotations

from typing import Any

import numpy as np
from pymongo.database import Database
from pymongo.errors import DuplicateKeyError

from service.keyframe_rule import View
from service.store.frames import decode_depth_grid, encode_depth_grid

#: keyframes kept per robot and map
KEPT = 4


def _key(map_id: str, robot_id: str) -> str:
    return f"{map_id}\n{robot_id}"  # neither id may hold a newline (ClientId)


def _encode(k: View) -> dict[str, Any]:
    return {
        "frame_id": k.frame_id,
        "stamp": float(k.stamp),
        "pose": [float(v) for v in np.asarray(k.pose).reshape(-1)],
        "intrinsics": list(k.intrinsics),
        "grid": encode_depth_grid(k.grid),
    }


def _decode(doc: dict[str, Any]) -> View:
    fx, fy, cx, cy, width, height = doc["intrinsics"]
    grid = decode_depth_grid(doc["grid"])
    assert grid is not None
    return View(
        frame_id=doc["frame_id"],
        pose=np.asarray(doc["pose"], dtype=np.float64).reshape(4, 4),
        intrinsics=(float(fx), float(fy), float(cx), float(cy), int(width), int(height)),
        grid=grid,
        stamp=float(doc["stamp"]),
    )


class KeyframeRepository:
    def __init__(self, db: Database[dict[str, Any]]) -> None:
        self._col = db["keyframes"]

    def _recent(self, key: str) -> list[dict[str, Any]] | None:
        doc = self._col.find_one({"_id": key})
        return None if doc is None else list(doc.get("recent") or [])

    def last(self, map_id: str, robot_id: str, before: float) -> View | None:
        """The robot's latest keyframe at or before ``before`` (a frame's stamp, seconds),
        else its earliest kept one; None before its first."""
        recent = self._recent(_key(map_id, robot_id))
        if not recent:
            return None
        earlier = [d for d in recent if d["stamp"] <= before]
        return _decode(earlier[-1] if earlier else recent[0])

    def put(self, map_id: str, robot_id: str, keyframe: View) -> None:
        """Add ``keyframe`` to the robot's kept ones (the KEPT latest by stamp). Callers
        serialise one robot's writes (``IngestService`` holds a lock per robot and map)."""
        key = _key(map_id, robot_id)
        recent = self._recent(key)
        if recent is None:  # insert, not upsert: nx-27017 0.8.1 drops a filter's _id
            try:
                self._col.insert_one({"_id": key, "recent": [_encode(keyframe)]})
                return
            except DuplicateKeyError:
                recent = self._recent(key) or []
        kept = [d for d in recent if d["frame_id"] != keyframe.frame_id] + [_encode(keyframe)]
        kept.sort(key=lambda d: (d["stamp"], d["frame_id"]))
        # the whole list with $set: nx-27017 0.8.1 stores a sub-document pushed as a string
        self._col.update_one({"_id": key}, {"$set": {"recent": kept[-KEPT:]}})
