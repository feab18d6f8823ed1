"""Schedules of batch jobs on the wire (``/v1/schedules``, admin)."""

from __future__ import annotations

from datetime import datetime
from typing import Annotated, Any

from pydantic import BaseModel, ConfigDict, Field, Strict, model_validator

from models.clock import from_optional_ts, from_ts
from models.common import Flag, StrictModel
from models.jobs import JobKind

#: Job kinds a schedule may start (frames come from robots, activations from operators).
SCHEDULABLE = (JobKind.RECLUSTER.value, JobKind.SWEEP.value)


class ScheduleIn(StrictModel):
    """A schedule: a 5-field cron expression in UTC (``"0 3 * * *"``: daily at 03:00) or a
    fixed interval, and the job to start. For ``recluster``, ``params`` is the body of
    ``POST /v1/maps/{map}/recluster`` plus ``map_id``; for ``sweep``, that of
    ``POST /v1/maps/{map}/sweep`` plus ``map_id``."""

    model_config = ConfigDict(json_schema_extra={"anyOf": [
        {"required": ["cron"], "properties": {"cron": {"type": "string"},
                                              "interval_s": {"type": "null"}}},
        {"required": ["interval_s"], "properties": {"interval_s": {"type": "number"},
                                                    "cron": {"type": "null"}}},
    ]})  # fmt: skip  (exactly one of cron and interval_s, as _one_timing checks)

    name: Annotated[str, Field(min_length=1, max_length=200)]
    kind: Annotated[
        str, Field(description=f"one of {', '.join(SCHEDULABLE)}", json_schema_extra={
            "enum": list(SCHEDULABLE)})
    ]  # fmt: skip
    params: dict[str, Any] = Field(default_factory=dict)
    cron: Annotated[str, Field(max_length=200)] | None = None
    interval_s: Annotated[float, Strict(), Field(ge=1, le=366 * 86400)] | None = None
    enabled: Flag = True

    @model_validator(mode="after")
    def _one_timing(self) -> ScheduleIn:
        if (self.cron is None) == (self.interval_s is None):
            raise ValueError("give exactly one of cron and interval_s")
        if self.kind not in SCHEDULABLE:
            raise ValueError(f"kind must be one of {', '.join(SCHEDULABLE)}")
        return self


class SchedulePatch(StrictModel):
    name: Annotated[str, Field(min_length=1, max_length=200)] | None = None
    params: dict[str, Any] | None = None
    cron: Annotated[str, Field(max_length=200)] | None = None
    interval_s: Annotated[float, Strict(), Field(ge=1, le=366 * 86400)] | None = None
    enabled: Flag | None = None


class SchedulePublic(BaseModel):
    schedule_id: int
    name: str
    kind: str
    params: dict[str, Any]
    cron: str | None = None
    interval_s: float | None = None
    enabled: bool
    next_run_at: datetime | None = None
    last_run_at: datetime | None = None
    last_job_id: str | None = None
    runs: int
    created_at: datetime


class ScheduleDoc(BaseModel):
    """A ``schedules`` document as the repository reads it: the stored epoch seconds, 0 and
    "" for "never" and "none", decoded (``service/store/schedules.py``)."""

    id: int
    name: str
    kind: str
    params: dict[str, Any]
    cron: str | None
    interval_s: float | None
    enabled: bool
    next_run_at: float | None  # epoch seconds
    last_run_at: float | None
    last_job_id: str | None
    runs: int
    created_at: float

    @classmethod
    def from_mongo(cls, doc: dict[str, Any]) -> ScheduleDoc:
        return cls(
            id=int(doc["_id"]),
            name=doc["name"],
            kind=doc["kind"],
            params=doc.get("params") or {},
            cron=doc.get("cron") or None,
            interval_s=doc.get("interval_s") or None,
            enabled=bool(doc.get("enabled")),
            next_run_at=doc.get("next_run_at") or None,
            last_run_at=doc.get("last_run_at") or None,
            last_job_id=doc.get("last_job_id") or None,
            runs=int(doc.get("runs", 0)),
            created_at=float(doc["created_at"]),
        )

    def to_public(self) -> SchedulePublic:
        return SchedulePublic(
            schedule_id=self.id,
            name=self.name,
            kind=self.kind,
            params=self.params,
            cron=self.cron,
            interval_s=self.interval_s,
            enabled=self.enabled,
            next_run_at=from_optional_ts(self.next_run_at),
            last_run_at=from_optional_ts(self.last_run_at),
            last_job_id=self.last_job_id,
            runs=self.runs,
            created_at=from_ts(self.created_at),
        )
