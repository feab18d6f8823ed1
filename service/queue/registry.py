"""Job kinds registered by name: the worker looks a claimed job's handler up here."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol

if TYPE_CHECKING:
    from service.queue.jobs import Job
    from service.queue.manager import JobManager
    from service.store import Store


class JobContext(Protocol):
    """What a handler gets besides its params."""

    store: Store
    job: Job
    jobs: JobManager  # the queue the job came from (to ask about other jobs)

    def progress(self, fraction: float, stage: str) -> None: ...

    @property
    def lease_lost(self) -> bool: ...


Handler = Callable[[JobContext, dict[str, Any]], "dict[str, Any] | None"]
DeadHook = Callable[["Store", "Job"], None]


@dataclass(frozen=True)
class JobKindSpec:
    name: str
    handler: Handler
    #: called once when a job of this kind is dead-lettered (e.g. mark the frame failed)
    on_dead: DeadHook | None = None


class JobRegistry:
    def __init__(self) -> None:
        self._kinds: dict[str, JobKindSpec] = {}

    def register(self, name: str, handler: Handler, *, on_dead: DeadHook | None = None) -> None:
        if name in self._kinds:
            raise ValueError(f"job kind {name!r} registered twice")
        self._kinds[name] = JobKindSpec(name, handler, on_dead)

    def get(self, name: str) -> JobKindSpec | None:
        return self._kinds.get(name)

    def names(self) -> list[str]:
        return sorted(self._kinds)
