"""Job bodies: wire the pure perception code to the store. ``build_registry`` lists them."""

from __future__ import annotations

from models.jobs import JobKind
from service.queue.registry import JobRegistry
from worker.jobs import activate, backtrack, compact, process_frame, recluster, sweep


def build_registry() -> JobRegistry:
    registry = JobRegistry()
    registry.register(JobKind.PROCESS_FRAME.value, process_frame.run, on_dead=process_frame.on_dead)
    registry.register(JobKind.RECLUSTER.value, recluster.run, on_dead=recluster.on_dead)
    registry.register(JobKind.ACTIVATE.value, activate.run)
    registry.register(JobKind.SWEEP.value, sweep.run, on_dead=sweep.on_dead)
    registry.register(JobKind.COMPACT.value, compact.run)
    registry.register(JobKind.BACKTRACK.value, backtrack.run)
    return registry
