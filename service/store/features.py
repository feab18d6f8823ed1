"""The sparse feature map (Mason 2012 Sec. V) and the disappearance events found with it.

Clusters are kept per map and 1 m x-y cell, one document a cell holding its clusters as
packed arrays (a frame reads the dozen cells around it in one round trip, whatever the size
of the map) and the ids of the frames its clusters refer to. Events are documents of their
own, found by time and by the clusters they hold."""

from __future__ import annotations

from dataclasses import dataclass, field
from datetime import datetime
from typing import Any

import numpy as np
from bson import Binary
from pymongo import ASCENDING
from pymongo.database import Database

from models.clock import ts
from models.world import FeatureEvent
from service.store.util import Write, apply_all, encode, find_ids

#: x-y side of a feature-map cell
CELL_M = 1.0


@dataclass
class FeatureCell:
    """One cell's clusters: named parallel arrays (``worker.feature_map.FeatureClusters``'s
    fields, frame references as indices into ``frame_ids``)."""

    cell: tuple[int, int]
    arrays: dict[str, np.ndarray] = field(default_factory=dict)
    frame_ids: list[str] = field(default_factory=list)

    @property
    def size(self) -> int:
        ids = self.arrays.get("ids")
        return 0 if ids is None else int(ids.size)


def cell_of(x: float, y: float) -> tuple[int, int]:
    return int(np.floor(x / CELL_M)), int(np.floor(y / CELL_M))


def cells_of(points: np.ndarray) -> np.ndarray:
    """``cell_of`` of each map point (N, 3): (N, 2) int64."""
    return np.floor(np.asarray(points, dtype=np.float64)[:, :2] / CELL_M).astype(np.int64)


def _cell_id(map_id: str, cell: tuple[int, int]) -> str:
    return f"{map_id}|{cell[0]}|{cell[1]}"


def _pack(arrays: dict[str, np.ndarray]) -> dict[str, Any]:
    """Each array as its raw bytes with dtype and shape (np.load of an npz per cell was
    most of a frame's read time)."""
    return {
        name: {"dtype": a.dtype.str, "shape": list(a.shape),
               "data": Binary(np.ascontiguousarray(a).tobytes())}  # fmt: skip
        for name, a in arrays.items()
    }


def _unpack(stored: dict[str, Any]) -> dict[str, np.ndarray]:
    return {
        name: np.frombuffer(bytes(v["data"]), dtype=np.dtype(v["dtype"]))
        .reshape(v["shape"])
        .copy()
        for name, v in stored.items()
    }


class FeatureCellRepository:
    def __init__(self, db: Database[dict[str, Any]]) -> None:
        self._col = db["feature_cells"]

    def load(self, map_id: str, cells: list[tuple[int, int]]) -> list[FeatureCell]:
        """The stored cells among ``cells`` (absent ones have no clusters)."""
        docs = find_ids(self._col, [_cell_id(map_id, c) for c in cells])
        return [
            FeatureCell(
                (int(d["cell"][0]), int(d["cell"][1])), _unpack(d["data"]), list(d["frames"])
            )
            for d in docs
        ]

    def save(self, map_id: str, cells: list[FeatureCell], now: datetime) -> None:
        """Write the cells (an empty one is removed) in one bulk write."""
        ops = []
        for c in cells:
            key = _cell_id(map_id, c.cell)
            if c.size == 0:
                self._col.delete_one({"_id": key})
                continue
            ops.append(
                Write(
                    {"_id": key},
                    {"$set": {"map_id": map_id, "cell": list(c.cell), "clusters": c.size,
                              "data": _pack(c.arrays), "frames": c.frame_ids,
                              "updated_at": ts(now)}},  # fmt: skip
                    upsert=True,
                )
            )
        apply_all(self._col, ops)

    def sizes(self, map_id: str) -> tuple[int, int]:
        """(cells, clusters) of a map's feature map."""
        cells = clusters = 0
        for d in self._col.find({"map_id": map_id}, {"clusters": 1}):
            cells += 1
            clusters += int(d.get("clusters") or 0)
        return cells, clusters


class FeatureEventRepository:
    def __init__(self, db: Database[dict[str, Any]]) -> None:
        self._col = db["feature_events"]

    def save(self, event: FeatureEvent) -> None:
        doc = encode(event.model_dump(mode="python", exclude={"event_id"}))
        doc["frame_ids"] = sorted({s.frame_id for s in event.segments})  # for ``seen_in``
        self._col.update_one({"_id": event.id}, {"$set": doc}, upsert=True)

    def delete(self, event_ids: list[str]) -> None:
        if event_ids:
            self._col.delete_many({"_id": {"$in": event_ids}})

    def holding(
        self, map_id: str, cluster_ids: list[int], *, kind: str | None = None
    ) -> list[FeatureEvent]:
        """Events of the map (of ``kind``) that hold any of these clusters."""
        return self._any_of(map_id, "clusters", cluster_ids, kind)

    def seen_in(
        self, map_id: str, frame_ids: list[str], *, kind: str | None = None
    ) -> list[FeatureEvent]:
        """Events of the map (of ``kind``) with a segment in any of these frames."""
        return self._any_of(map_id, "frame_ids", frame_ids, kind)

    def _any_of(
        self, map_id: str, field: str, values: list[Any], kind: str | None
    ) -> list[FeatureEvent]:
        """Events of the map (of ``kind``) whose array ``field`` holds any of ``values``."""
        if not values:
            return []
        query: dict[str, Any] = {"map_id": map_id, field: {"$in": values}}
        if kind:
            query["kind"] = kind
        return [FeatureEvent.model_validate(d) for d in self._col.find(query)]

    def between(
        self, map_id: str, start: float, end: float, *, kind: str | None = None
    ) -> list[FeatureEvent]:
        """Events noticed in [start, end), oldest first."""
        query: dict[str, Any] = {"map_id": map_id, "noticed_at": {"$gte": start, "$lt": end}}
        if kind:
            query["kind"] = kind
        cur = self._col.find(query).sort([("noticed_at", ASCENDING), ("_id", ASCENDING)])
        return [FeatureEvent.model_validate(d) for d in cur]
