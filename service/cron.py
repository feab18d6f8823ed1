"""Five-field cron expressions (minute hour day-of-month month day-of-week), in UTC.

Fields take ``*``, numbers, ranges ``a-b``, lists ``a,b`` and steps ``*/n`` / ``a-b/n``;
day-of-week 0-7 with 0 and 7 Sunday; names are not supported. As in Vixie cron, when both
day-of-month and day-of-week are restricted a day matching either one matches.
"""

from __future__ import annotations

from dataclasses import dataclass
from datetime import UTC, datetime, timedelta

#: The furthest ahead a next run is looked for (covers Feb 29 with any weekday).
MAX_DAYS_AHEAD = 366 * 8


class CronError(ValueError):
    """An expression that is not valid cron; the message says which field and why."""


_FIELDS = (("minute", 0, 59), ("hour", 0, 23), ("day", 1, 31), ("month", 1, 12), ("weekday", 0, 7))


def _field(text: str, name: str, lo: int, hi: int) -> frozenset[int]:
    values: set[int] = set()
    for part in text.split(","):
        body, _, step_text = part.partition("/")
        try:
            step = int(step_text) if step_text else 1
            if body == "*":
                a, b = lo, hi
            elif "-" in body:
                a_text, b_text = body.split("-", 1)
                a, b = int(a_text), int(b_text)
            else:
                a = b = int(body)
                if step_text:
                    b = hi
        except ValueError as exc:
            raise CronError(f"{name}: {part!r} is not a number, range or step") from exc
        if step < 1:
            raise CronError(f"{name}: step must be at least 1")
        if not (lo <= a <= hi and lo <= b <= hi and a <= b):
            raise CronError(f"{name}: {part!r} is outside {lo}-{hi}")
        values.update(range(a, b + 1, step))
    return frozenset(values)


@dataclass(frozen=True)
class Cron:
    minutes: frozenset[int]
    hours: frozenset[int]
    days: frozenset[int]
    months: frozenset[int]
    weekdays: frozenset[int]  # 0 = Sunday
    any_day: bool
    any_weekday: bool

    @classmethod
    def parse(cls, expression: str) -> Cron:
        parts = expression.split()
        if len(parts) != 5:
            raise CronError(
                f"cron needs 5 fields (minute hour day month weekday), got {len(parts)}"
            )
        m, h, d, mo, wd = (
            _field(p, name, lo, hi) for p, (name, lo, hi) in zip(parts, _FIELDS, strict=True)
        )
        weekdays = frozenset(0 if x == 7 else x for x in wd)
        return cls(m, h, d, mo, weekdays, parts[2] == "*", parts[4] == "*")

    def _day_matches(self, day: datetime) -> bool:
        if day.month not in self.months:
            return False
        dom = day.day in self.days
        dow = (day.isoweekday() % 7) in self.weekdays
        if self.any_day and self.any_weekday:
            return True
        if self.any_day:
            return dow
        if self.any_weekday:
            return dom
        return dom or dow

    def next_after(self, t: datetime) -> datetime:
        """The first matching minute strictly after ``t`` (aware or UTC-naive)."""
        t = t.astimezone(UTC) if t.tzinfo else t.replace(tzinfo=UTC)
        start = (t + timedelta(minutes=1)).replace(second=0, microsecond=0)
        day = start.replace(hour=0, minute=0)
        for _ in range(MAX_DAYS_AHEAD):
            if self._day_matches(day):
                for hour in sorted(self.hours):
                    for minute in sorted(self.minutes):
                        candidate = day.replace(hour=hour, minute=minute)
                        if candidate >= start:
                            return candidate
            day += timedelta(days=1)
        raise CronError("the expression matches no time in the next 8 years")


def next_run(cron: str | None, interval_s: float | None, after: float) -> float:
    """The next run (epoch seconds) strictly after ``after``: of a cron expression, or of a
    fixed interval counted from ``after``."""
    if cron:
        return Cron.parse(cron).next_after(datetime.fromtimestamp(after, UTC)).timestamp()
    if interval_s and interval_s > 0:
        return after + float(interval_s)
    raise CronError("a schedule needs a cron expression or a positive interval")
