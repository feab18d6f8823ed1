"""Five-field cron expressions (minute hour day-of-month month day-of-week), in UTC.

The parsing and the search for the next match are ``cronsim``'s (Debian cron semantics:
ranges, lists, steps, names, 0 and 7 both Sunday, and a day matching either the
day-of-month or the day-of-week field when both are restricted). This module keeps the
service's contract on top: exactly five fields, times in UTC, and one error type whose
message names the field.
"""

from __future__ import annotations

from datetime import UTC, datetime

from cronsim import CronSim, CronSimError

#: cronsim's message words, mapped to the names our API documents for the fields.
_FIELD_NAMES = {"minute": "minute", "hour": "hour", "day-of-month": "day", "month": "month",
                "day-of-week": "weekday"}  # fmt: skip


class CronError(ValueError):
    """An expression that is not valid cron; the message says which field and why."""


def next_after(expression: str, t: datetime) -> datetime:
    """The first matching minute strictly after ``t`` (aware, or naive meaning UTC)."""
    fields = expression.split()
    if len(fields) != 5:
        raise CronError(
            f"cron needs 5 fields (minute hour day month weekday), got {len(fields)}"
        )
    t = t.astimezone(UTC) if t.tzinfo else t.replace(tzinfo=UTC)
    try:
        return next(CronSim(" ".join(fields), t))
    except CronSimError as exc:
        raise CronError(_explain(str(exc), fields)) from exc
    except StopIteration as exc:  # cronsim gives up after about 50 years
        raise CronError("the expression matches no time") from exc


def _explain(message: str, fields: list[str]) -> str:
    for word, name in _FIELD_NAMES.items():
        if word in message.lower():
            index = list(_FIELD_NAMES).index(word)
            return f"{name}: {fields[index]!r} is not valid ({message})"
    return message


def next_run(cron: str | None, interval_s: float | None, after: float) -> float:
    """The next run (epoch seconds) strictly after ``after``: of a cron expression, or of a
    fixed interval counted from ``after``."""
    if cron:
        return next_after(cron, datetime.fromtimestamp(after, UTC)).timestamp()
    if interval_s and interval_s > 0:
        return after + float(interval_s)
    raise CronError("a schedule needs a cron expression or a positive interval")
