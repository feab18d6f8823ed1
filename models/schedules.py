"""Schedules of batch jobs on the wire (``/v1/schedules``, admin)."""

from __future__ import annotations

from datetime import datetime
from typing import Annotated, Any

from pydantic import BaseModel, ConfigDict, Field, Strict, model_validator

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
