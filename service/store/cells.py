"""The spatial grid index: per map and 10 cm cell, the ids of the most recent segments whose
footprint covers it. A lookup reads a handful of cell documents by id, so its cost does not
grow with the size of the map (Mason 2014 Sec. VI-A's candidate search)."""

from __future__ import annotations

from typing import Any

from pymongo import UpdateOne
from pymongo.database import Database

from service.store.util import find_ids

#: Segments remembered per cell (the most recent). A static object seen a thousand times
#: is still found: its latest sightings are in its cells.
SEGMENTS_PER_CELL = 24


def _cell_id(map_id: str, cell: int) -> str:
    return f"{map_id}|{cell}"


class CellRepository:
    def __init__(self, db: Database[dict[str, Any]]) -> None:
        self._col = db["cells"]

    def add(self, map_id: str, segments: dict[str, list[int]]) -> None:
        """Index segments ({segment id: its cells}) in one bulk write."""
        by_cell: dict[int, list[str]] = {}
        for segment_id, cells in segments.items():
            for c in cells:
                by_cell.setdefault(c, []).append(segment_id)
        ops = [
            UpdateOne(
                {"_id": _cell_id(map_id, c)},
                {"$push": {"segs": {"$each": ids, "$slice": -SEGMENTS_PER_CELL}}},
                upsert=True,
            )
            for c, ids in by_cell.items()
        ]
        if ops:
            self._col.bulk_write(ops, ordered=False)

    def segments_by_cell(self, map_id: str, cells: list[int]) -> dict[int, list[str]]:
        """{cell: ids of its recent segments} for the cells that have any."""
        prefix = len(map_id) + 1
        return {
            int(doc["_id"][prefix:]): list(doc.get("segs") or [])
            for doc in find_ids(self._col, [_cell_id(map_id, c) for c in cells])
        }

    def lookup(self, map_id: str, cells: list[int]) -> set[str]:
        """Ids of recent segments in any of ``cells``."""
        ids = [_cell_id(map_id, c) for c in cells]
        found: set[str] = set()
        for doc in self._col.find({"_id": {"$in": ids}}, {"segs": 1}):
            found.update(doc.get("segs") or [])
        return found
