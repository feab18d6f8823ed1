"""Schedules of batch jobs (``schedules``): ``{_id: int, seq, name, kind, params, cron,
interval_s, enabled: 0|1, next_run_at, last_run_at, last_job_id, runs, created_at,
updated_at}`` (times as epoch seconds; 0 / "" for never / none).

A firing is a compare-and-set on ``next_run_at``: the scheduler that moves it from the value
it read to the next slot fires; any other sees the document changed and does not. The next
slot is computed from *now*, so slots missed while no scheduler ran fire once, not once each.
"""

from __future__ import annotations

from typing import Any

from pymongo import ReturnDocument
from pymongo.database import Database

from models.clock import ts, utcnow
from models.schedules import ScheduleDoc
from service.store.counters import CounterRepository


class ScheduleRepository:
    def __init__(self, db: Database[dict[str, Any]]) -> None:
        self._col = db["schedules"]
        self._counters = CounterRepository(db)

    def create(self, fields: dict[str, Any]) -> int:
        sid = self._counters.next("schedule")
        now = ts(utcnow())
        doc = {
            "_id": sid,
            "seq": sid,
            "last_run_at": 0.0,
            "last_job_id": "",
            "runs": 0,
            "created_at": now,
            "updated_at": now,
            **fields,
        }
        self._col.insert_one(doc)
        return sid

    def get(self, sid: int) -> ScheduleDoc | None:
        doc = self._col.find_one({"_id": sid})
        return ScheduleDoc.from_mongo(doc) if doc is not None else None

    def update(self, sid: int, fields: dict[str, Any]) -> bool:
        result = self._col.update_one(
            {"_id": sid}, {"$set": {**fields, "updated_at": ts(utcnow())}}
        )
        return result.matched_count == 1

    def delete(self, sid: int) -> bool:
        return self._col.delete_one({"_id": sid}).deleted_count == 1

    def page(self, *, limit: int, after: int | None) -> list[ScheduleDoc]:
        query: dict[str, Any] = {} if after is None else {"seq": {"$gt": after}}
        found = self._col.find(query).sort("seq", 1).limit(limit)
        return [ScheduleDoc.from_mongo(d) for d in found]

    def due(self, now: float) -> list[ScheduleDoc]:
        """Enabled schedules whose next run is at or before ``now``."""
        docs = self._col.find({"next_run_at": {"$lte": now}})
        return [ScheduleDoc.from_mongo(d) for d in docs if d.get("enabled")]

    def claim(self, sid: int, expected_next: float, next_run_at: float, now: float) -> bool:
        """Fire slot ``expected_next`` of schedule ``sid``: True for exactly one caller."""
        doc = self._col.find_one_and_update(
            {"_id": sid, "next_run_at": expected_next},
            {
                "$set": {"next_run_at": next_run_at, "last_run_at": now},
                "$inc": {"runs": 1},
            },
            return_document=ReturnDocument.AFTER,
        )
        return doc is not None

    def record_job(self, sid: int, job_id: str) -> None:
        self._col.update_one({"_id": sid}, {"$set": {"last_job_id": job_id}})
