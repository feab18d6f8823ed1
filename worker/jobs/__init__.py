"""Job bodies: wire the pure perception code to the store. ``build_registry`` lists them."""

from __future__ import annotations

from models.jobs import JobKind
from service.queue.registry import JobRegistry
from worker.jobs import process_frame


def build_registry() -> JobRegistry:
    registry = JobRegistry()
    registry.register(JobKind.PROCESS_FRAME.value, process_frame.run, on_dead=process_frame.on_dead)
    return registry
