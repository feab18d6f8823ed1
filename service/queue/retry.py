"""Retry policy: a small pure object deciding whether and when a failed job runs again."""

from __future__ import annotations

from dataclasses import dataclass
from datetime import datetime, timedelta

from service.queue.jobs import PermanentJobError


@dataclass(frozen=True)
class RetryAt:
    at: datetime


@dataclass(frozen=True)
class RetryPolicy:
    """Exponential backoff: the n-th failed attempt (n >= 1) waits
    ``min(max_delay_s, base_delay_s * 2 ** (n - 1))`` seconds; after ``max_attempts``
    attempts, or on a PermanentJobError, the job is dead-lettered (``decide`` -> None)."""

    max_attempts: int = 5
    base_delay_s: float = 2.0
    max_delay_s: float = 300.0

    def delay_s(self, attempts: int) -> float:
        return min(self.max_delay_s, self.base_delay_s * 2 ** max(attempts - 1, 0))

    def decide(
        self, exc: BaseException, attempts: int, now: datetime, *, max_attempts: int | None = None
    ) -> RetryAt | None:
        limit = self.max_attempts if max_attempts is None else max_attempts
        if isinstance(exc, PermanentJobError) or attempts >= limit:
            return None
        return RetryAt(now + timedelta(seconds=self.delay_s(attempts)))
