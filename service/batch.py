"""Starting batch work: a recluster, a sweep, an activation. Each creates its version
document (so it can be listed at once) and queues the job that fills it. The API and the
scheduler both start work through here."""

from __future__ import annotations

from typing import Any

from models.clock import ts, utcnow
from models.clustering import Algorithm, ClusteringState, ReclusterIn, SweepIn
from models.jobs import JobKind
from service.errors import Conflict, NotFound, ValidationFailed
from service.queue.manager import JobManager
from service.store import Store

ACTIVATABLE = {ClusteringState.READY.value, ClusteringState.INACTIVE.value}


def start_recluster(
    store: Store,
    jobs: JobManager,
    map_id: str,
    algorithm: str,
    params: dict[str, Any],
    *,
    start: float | None = None,
    end: float | None = None,
    activate: bool = False,
    job_id: str | None = None,
) -> tuple[int, str]:
    """(clustering id, job id) of a new clustering version of ``map_id``; 409 when the map
    has no segments yet (its job could only fail)."""
    if store.maps.get(map_id) is None:
        raise NotFound(f"map {map_id!r} not found", field="map_id")
    if not store.segments.any_in_map(map_id):
        raise Conflict(f"map {map_id!r} has no segments yet: nothing to recluster", field="map_id")
    cid = store.clusterings.create(
        map_id=map_id,
        algorithm=algorithm,
        params=params,
        state=ClusteringState.QUEUED.value,
        input={"from": start, "to": end},
        metrics={},
        diff={},
    )
    job = jobs.enqueue(
        JobKind.RECLUSTER.value,
        {"clustering_id": cid, "map_id": map_id, "algorithm": algorithm, "activate": activate},
        job_id=job_id,
        max_attempts=2,
    )
    store.clusterings.update(cid, job_id=job.id)
    return cid, job.id


def start_sweep(
    store: Store, jobs: JobManager, map_id: str, request: SweepIn, *, job_id: str | None = None
) -> tuple[int, str]:
    """(parameter set id, job id) of a new sweep of ``map_id``."""
    if store.maps.get(map_id) is None:
        raise NotFound(f"map {map_id!r} not found", field="map_id")
    pid = store.parameter_sets.create(
        map_id=map_id, state="queued", request=request.model_dump(), metrics={}
    )
    job = jobs.enqueue(
        JobKind.SWEEP.value,
        {"parameter_set_id": pid, "map_id": map_id},
        job_id=job_id,
        max_attempts=2,
    )
    store.parameter_sets.update(pid, job_id=job.id)
    return pid, job.id


def start_activation(store: Store, jobs: JobManager, clustering_id: int) -> str:
    """Job id of the activation of a computed clustering version."""
    doc = store.clusterings.get(clustering_id)
    if doc is None:
        raise NotFound(f"clustering {clustering_id} not found", field="clustering_id")
    if doc.state not in ACTIVATABLE:
        raise Conflict(
            f"clustering {clustering_id} is {doc.state.value}; only ready or inactive versions "
            "can be activated",
            field="clustering_id",
        )
    job = jobs.enqueue(JobKind.ACTIVATE.value, {"clustering_id": clustering_id}, max_attempts=3)
    return job.id


def start_parameter_set(
    store: Store, jobs: JobManager, parameter_set_id: int
) -> tuple[int, str]:
    """Use a sweep's thresholds: they become the map's settings (new frames use them), the
    set becomes the map's active one, and a ``graph`` recluster with them is started that
    activates itself when computed. (clustering id, job id) of that recluster."""
    doc = store.parameter_sets.get(parameter_set_id)
    if doc is None:
        raise NotFound(f"parameter set {parameter_set_id} not found", field="parameter_set_id")
    if doc.state not in ("ready", "active", "inactive"):
        raise Conflict(f"parameter set {parameter_set_id} is {doc.state}", field="parameter_set_id")
    map_id = doc.map_id
    settings = store.maps.settings(map_id).model_copy(
        update={
            "histogram_threshold": doc.histogram,
            "dimension_ratio_threshold": doc.dimension_ratio,
            "vfh_threshold": doc.vfh,
        }
    )
    store.maps.put_settings(map_id, settings)
    for other in store.parameter_sets.with_state("active"):
        if other.map_id == map_id:
            store.parameter_sets.update(other.id, state="inactive")
    store.parameter_sets.update(parameter_set_id, state="active", activated_at=ts(utcnow()))
    params = {"histogram": doc.histogram, "dimension_ratio": doc.dimension_ratio, "vfh": doc.vfh}
    return start_recluster(store, jobs, map_id, Algorithm.GRAPH.value, params, activate=True)


def scheduled_request(kind: str, params: dict[str, Any]) -> tuple[str, Any]:
    """Validate a schedule's params: (map id, the request model); raises ValidationFailed."""
    body = dict(params)
    map_id = body.pop("map_id", None)
    if not isinstance(map_id, str) or not map_id:
        raise ValidationFailed("params.map_id is required", field="params.map_id")
    try:
        if kind == JobKind.RECLUSTER.value:
            return map_id, ReclusterIn.model_validate(body)
        if kind == JobKind.SWEEP.value:
            return map_id, SweepIn.model_validate(body)
    except ValueError as exc:
        raise ValidationFailed(f"params: {exc}", field="params") from exc
    raise ValidationFailed(f"kind {kind!r} cannot be scheduled", field="kind")


def start_scheduled(
    store: Store, jobs: JobManager, kind: str, params: dict[str, Any], *, job_id: str
) -> str:
    """Start the work of a schedule firing; returns the job id."""
    map_id, request = scheduled_request(kind, params)
    if isinstance(request, ReclusterIn):
        _, jid = start_recluster(
            store, jobs, map_id, request.algorithm.value, request.params,
            start=ts(request.start) if request.start else None,
            end=ts(request.end) if request.end else None,
            activate=request.activate, job_id=job_id,
        )  # fmt: skip
        return jid
    _, jid = start_sweep(store, jobs, map_id, request, job_id=job_id)
    return jid
