"""The ``frames`` aggregate: meta, pose, intrinsics, blob ids and processing state."""

from __future__ import annotations

import zlib
from collections.abc import Iterator
from datetime import datetime
from typing import Any

import numpy as np
from bson import Binary
from pymongo.database import Database
from pymongo.errors import DuplicateKeyError

from models.clock import from_ts, ts, utcnow
from models.depth_grid import FrameView
from models.frames import FrameDoc, FrameState, FrameSummary, UnfinishedFrame, scoped_frame_id
from service.errors import AlreadyExists
from service.store.util import encode, newest_first

#: the counter (``counters``) of frames skipped near a keyframe, kept by ingest: they are too
#: many to count by their state on the embedded database
SKIPPED_COUNTER = "frames_skipped"



def encode_depth_grid(grid: np.ndarray) -> dict[str, Any]:
    """A frame's depth grid (uint16 mm) as stored: its shape and zlib-compressed bytes."""
    data = zlib.compress(np.ascontiguousarray(grid, dtype="<u2").tobytes(), 6)
    return {"shape": list(grid.shape), "mm": Binary(data)}


def decode_depth_grid(doc: dict[str, Any] | None) -> np.ndarray | None:
    if not doc:
        return None
    grid = np.frombuffer(zlib.decompress(doc["mm"]), dtype="<u2")
    return grid.reshape(doc["shape"])


def _listed(map_id: str | None, state: FrameState | None) -> dict[str, Any]:
    """The filter of a frame listing: optionally one map, one state."""
    query: dict[str, Any] = {}
    if map_id is not None:
        query["map_id"] = map_id
    if state is not None:
        query["state"] = state.value
    return query


class FrameRepository:
    def __init__(self, db: Database[dict[str, Any]]) -> None:
        self._col = db["frames"]

    def insert(self, doc: FrameDoc) -> None:
        """Insert a new frame; raises AlreadyExists when its id, or its robot's own id of it,
        is taken."""
        if doc.client_frame_id is None:  # unique with robot_id: never null
            doc.client_frame_id = doc.id
        try:
            self._col.insert_one(encode(doc.to_mongo()))
        except DuplicateKeyError as exc:
            raise AlreadyExists(f"frame {doc.id} exists", field="meta.frame_id") from exc

    def for_new_frame(
        self, robot_id: str, client_frame_id: str
    ) -> tuple[FrameDoc | None, FrameDoc | None]:
        """For a frame a robot posts with its own id, in one round trip by ``_id`` (the
        embedded server scans for a compound key or an ``$or``; the compound unique index
        only keeps the pair unique): (the robot's frame of that id, if any;
        the frame whose service id it is, if any). A robot's frame has its own id as its
        service id, or ``scoped_frame_id``'s."""
        ids = [client_frame_id, scoped_frame_id(client_frame_id, robot_id)]
        mine = taken = None
        for raw in self._col.find({"_id": {"$in": ids}}):
            doc = FrameDoc.model_validate(raw)
            if doc.robot_id == robot_id and doc.client_frame_id in (client_frame_id, None):
                mine = doc  # None: a frame stored before migration 0007 ran
            if doc.id == client_frame_id:
                taken = doc
        return mine, taken

    def by_robot(self, robot_id: str, client_frame_id: str) -> FrameDoc | None:
        """A robot's frame by the robot's own id of it."""
        return self.for_new_frame(robot_id, client_frame_id)[0]

    def get(self, frame_id: str) -> FrameDoc | None:
        raw = self._col.find_one({"_id": frame_id})
        return FrameDoc.model_validate(raw) if raw else None

    def get_many(self, frame_ids: list[str]) -> dict[str, FrameDoc]:
        return {
            raw["_id"]: FrameDoc.model_validate(raw)
            for raw in self._col.find({"_id": {"$in": frame_ids}})
        }

    def set_state(
        self, frame_id: str, state: FrameState, *, only_from: FrameState | None = None
    ) -> bool:
        """Move a frame to ``state`` (optionally only from ``only_from``); True if it moved."""
        query: dict[str, Any] = {"_id": frame_id}
        if only_from is not None:
            query["state"] = only_from.value
        return self._col.update_one(query, {"$set": {"state": state.value}}).modified_count == 1

    def mark_processed(
        self,
        frame_id: str,
        summary: FrameSummary,
        *,
        processed_at: datetime | None = None,
        depth_grid: np.ndarray | None = None,
    ) -> None:
        """Processed, with its summary and (for the changes query) its depth grid
        (``models.depth_grid``)."""
        update: dict[str, Any] = {
            "state": FrameState.PROCESSED.value,
            "summary": summary.model_dump(),
            "processed_at": ts(processed_at or utcnow()),
            "error": None,
        }
        if depth_grid is not None:
            update["depth_grid"] = encode_depth_grid(depth_grid)
        self._col.update_one({"_id": frame_id}, {"$set": update})

    def mark_planes_done(self, frame_id: str) -> None:
        """The frame's plane observations are in the map's plane state (one of the
        pipeline's ordered stages, ``worker.jobs.frame_order``)."""
        self._col.update_one({"_id": frame_id}, {"$set": {"planes_done": True}})

    def mark_features_done(self, frame_id: str) -> None:
        """The frame is folded into the map's feature map (a retry must not fold it twice)."""
        self._col.update_one({"_id": frame_id}, {"$set": {"features_done": True}})

    def unfinished_before(
        self,
        map_id: str,
        stamp: datetime,
        frame_id: str,
        *,
        planes_pending: bool = False,
        features_pending: bool = False,
    ) -> list[UnfinishedFrame]:
        """The map's queued or processing frames ordered before
        (``stamp``, ``frame_id``); with ``planes_pending`` only those whose planes are not in
        the map's state yet (``mark_planes_done``), with ``features_pending`` those not in
        its feature map yet (``mark_features_done``). One query per state (the embedded
        database serves an equality from its single-field index; the unfinished frames are
        few)."""
        mine = (ts(stamp), frame_id)
        fields = {"stamp": 1, "job_id": 1, "planes_done": 1, "features_done": 1}
        found = []
        for state in (FrameState.QUEUED, FrameState.PROCESSING):
            query = {"state": state.value, "map_id": map_id, "stamp": {"$lte": mine[0]}}
            for d in self._col.find(query, fields):
                passed = (planes_pending and d.get("planes_done")) or (
                    features_pending and d.get("features_done")
                )
                if (d["stamp"], d["_id"]) < mine and not passed:
                    found.append(UnfinishedFrame(d["_id"], str(d.get("job_id")), d["stamp"]))
        return sorted(found, key=lambda f: (f.stamp, f.id))

    def images_due(self, now: datetime, *, limit: int = 500) -> list[FrameDoc]:
        """Frames whose raw images are due to be dropped (``images_until`` passed)."""
        cursor = self._col.find({"images_until": {"$lte": ts(now)}}).limit(limit)
        return [FrameDoc.model_validate(raw) for raw in cursor]

    def processed_images_before(self, cutoff: datetime, *, limit: int = 500) -> list[FrameDoc]:
        """Processed frames received before ``cutoff`` that still keep their raw images
        (the days-to-keep policy; by the (state, received_at) index)."""
        query = {"state": FrameState.PROCESSED.value, "received_at": {"$lt": ts(cutoff)},
                 "images_dropped_at": None}  # fmt: skip
        return [FrameDoc.model_validate(raw) for raw in self._col.find(query).limit(limit)]

    def mark_images_dropped(self, frame_ids: list[str], at: datetime) -> None:
        self._col.update_many(
            {"_id": {"$in": frame_ids}},
            {"$set": {"images_dropped_at": ts(at)}, "$unset": {"images_until": ""}},
        )

    def set_icp_cloud(self, frame_id: str, blob_id: str) -> None:
        self._col.update_one({"_id": frame_id}, {"$set": {"icp_cloud_blob": blob_id}})

    def mark_failed(self, frame_id: str, error: str) -> None:
        self._col.update_one(
            {"_id": frame_id},
            {
                "$set": {
                    "state": FrameState.FAILED.value,
                    "error": error,
                    "processed_at": ts(utcnow()),
                }
            },
        )

    def queued_job_ids(self, *, received_before: datetime, limit: int = 500) -> dict[str, str]:
        """{job_id: frame_id} of the oldest frames still queued, received before the cutoff."""
        cursor = self._col.find(
            {"state": FrameState.QUEUED.value, "received_at": {"$lt": ts(received_before)}},
            {"job_id": 1},
        ).limit(limit)
        return {raw["job_id"]: raw["_id"] for raw in cursor}

    def page(
        self,
        *,
        map_id: str | None = None,
        state: FrameState | None = None,
        limit: int = 50,
        after: str | None = None,
    ) -> list[FrameDoc]:
        """Frames in id order, ``limit`` after the cursor id ``after``."""
        query = _listed(map_id, state)
        if after is not None:
            query["_id"] = {"$gt": after}
        cursor = self._col.find(query).sort("_id", 1).limit(limit)
        return [FrameDoc.model_validate(raw) for raw in cursor]

    def newest(
        self,
        *,
        map_id: str | None = None,
        state: FrameState | None = None,
        limit: int = 50,
        before: tuple[float, str] | None = None,
    ) -> list[FrameDoc]:
        """Frames newest first (by stamp, then id), ``limit`` after the cursor (stamp, id)
        ``before``: the range is read by the stamp index, ties filtered here."""
        query = _listed(map_id, state)
        if before is not None:
            query["stamp"] = {"$lte": before[0] + 0.001}
        cursor = self._col.find(query).sort([("stamp", -1), ("_id", -1)]).limit(limit + 50)
        docs = [FrameDoc.model_validate(raw) for raw in cursor]
        if before is not None:
            docs = [d for d in docs if (round(d.stamp.timestamp(), 3), d.id) < before]
        return docs[:limit]

    def stamp_range(self, map_id: str) -> tuple[datetime, datetime] | None:
        """The first and the last stamp of a map's frames (None: no frame yet)."""
        ends = []
        for direction in (1, -1):
            found = self._col.find({"map_id": map_id}, {"stamp": 1}).sort("stamp", direction)
            doc = next(iter(found.limit(1)), None)
            if doc is None:
                return None
            ends.append(from_ts(doc["stamp"]))
        return ends[0], ends[1]

    def views(
        self, map_id: str, start: float, end: float, *, page: int = 256
    ) -> Iterator[FrameView]:
        """Pose, intrinsics and depth grid (decoded; None for frames stored without one) of
        the processed frames of a map in [start, end], newest first, read a page at a time
        as the caller iterates (``newest_first``; the map is filtered here): a caller that
        stops at the first frame that answers reads a long window only as far as it needs
        (a day of 20,000 frames took 3.4 s to read whole on the embedded database)."""
        fields = {"pose": 1, "intrinsics": 1, "stamp": 1, "map_id": 1, "state": 1, "depth_grid": 1}
        for docs in newest_first(self._col, {}, fields, upper=end, lower=start, page=page):
            for d in docs:
                if d["map_id"] == map_id and d["state"] == FrameState.PROCESSED.value:
                    yield FrameView(
                        id=d["_id"], pose=d["pose"], intrinsics=d["intrinsics"], stamp=d["stamp"],
                        map_id=d["map_id"], state=d["state"],
                        depth_grid=decode_depth_grid(d.get("depth_grid")),
                    )  # fmt: skip

    def count(self, **query: Any) -> int:
        return self._col.count_documents(query)

    def count_by_state(self, *, skipped: int = 0) -> dict[str, int]:
        """Frames per state (without ``count_documents``, which scans on nx-27017):
        ``skipped`` is given (SKIPPED_COUNTER), ``processed`` is the rest of the estimated
        total."""
        counts = {
            s.value: len(list(self._col.find({"state": s.value}, {"_id": 1})))
            for s in FrameState
            if s not in (FrameState.PROCESSED, FrameState.SKIPPED)
        }
        counts[FrameState.SKIPPED.value] = skipped
        rest = self._col.estimated_document_count() - sum(counts.values())
        counts[FrameState.PROCESSED.value] = max(rest, 0)
        return {k: v for k, v in counts.items() if v}
