"""Batch reclustering: start a recluster or a parameter sweep of a map, list and inspect
clustering versions and parameter sets, activate one (rollback = activate an older one).
Work runs as jobs; answers are 202 with the job id (poll ``GET /v1/jobs/{id}``)."""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, Path, Query, status

from api.deps import JobsDep, Operator, StoreDep
from api.pagination import IntCursorQuery, LimitQuery, int_cursor, next_cursor
from api.routes.objects_common import IdPath
from models.clock import ts
from models.clustering import (
    ClusteringAccepted,
    ClusteringDoc,
    ClusteringPublic,
    ParameterSetDoc,
    ParameterSetPublic,
    ReclusterIn,
    SweepAccepted,
    SweepIn,
)
from models.common import ID_PATTERN, ErrorResponse, Page
from service.batch import start_activation, start_parameter_set, start_recluster, start_sweep
from service.errors import NotFound
from service.store import Store

router = APIRouter(tags=["reclustering"])
_ERRORS: dict[int | str, dict[str, Any]] = {
    s: {"model": ErrorResponse} for s in (401, 403, 404, 409, 422)
}
MapPath = Annotated[str, Path(pattern=ID_PATTERN, max_length=128)]
MapQuery = Annotated[str | None, Query(pattern=ID_PATTERN, max_length=128)]


@router.post(
    "/v1/maps/{map_id}/recluster",
    response_model=ClusteringAccepted,
    status_code=status.HTTP_202_ACCEPTED,
    responses=_ERRORS,
)
def recluster(
    map_id: MapPath, body: ReclusterIn, store: StoreDep, jobs: JobsDep, _: Operator
) -> ClusteringAccepted:
    """Recluster a map's segments (optionally those of a time window) with an algorithm:
    ``graph`` (the stored edges under thresholds H, V, F), ``dp-words`` (Mason 2012's
    Dirichlet-process tracker over visual words) or ``kmeans-words`` (its K-means
    baseline). The result is a new clustering version; the live graph changes only when
    it is activated (``activate: true`` does that when it is computed)."""
    cid, job_id = start_recluster(
        store,
        jobs,
        map_id,
        body.algorithm.value,
        body.params,
        start=ts(body.start) if body.start else None,
        end=ts(body.end) if body.end else None,
        activate=body.activate,
    )
    return ClusteringAccepted(clustering_id=cid, job_id=job_id)


@router.get("/v1/clusterings", response_model=Page[ClusteringPublic], responses=_ERRORS)
def list_clusterings(
    store: StoreDep,
    _: Operator,
    map_id: MapQuery = None,
    limit: LimitQuery = 50,
    cursor: IntCursorQuery = None,
) -> Page[ClusteringPublic]:
    """Clustering versions, newest first."""
    docs = store.clusterings.page(map_id=map_id, limit=limit, after=int_cursor(cursor))
    return Page[ClusteringPublic](
        data=[d.to_public() for d in docs],
        count=len(docs),
        next_cursor=next_cursor([str(d.id) for d in docs], limit),
    )


def _clustering(store: Store, clustering_id: int) -> ClusteringDoc:
    doc = store.clusterings.get(clustering_id)
    if doc is None:
        raise NotFound(f"clustering {clustering_id} not found", field="clustering_id")
    return doc


@router.get("/v1/clusterings/{clustering_id}", response_model=ClusteringPublic, responses=_ERRORS)
def get_clustering(clustering_id: IdPath, store: StoreDep, _: Operator) -> ClusteringPublic:
    """One version: algorithm, parameters, metrics, and its diff against the version that
    was active when it was computed (clusters split, merged, created, retired)."""
    return _clustering(store, clustering_id).to_public()


@router.post(
    "/v1/clusterings/{clustering_id}/activate",
    response_model=ClusteringAccepted,
    status_code=status.HTTP_202_ACCEPTED,
    responses=_ERRORS,
)
def activate(
    clustering_id: IdPath, store: StoreDep, jobs: JobsDep, _: Operator
) -> ClusteringAccepted:
    """Make a version the live graph, atomically: readers see the old graph or the new one,
    never a mix. Ids stay stable (clusters are mapped onto current ids by maximum overlap).
    Activating an older version rolls back to it."""
    return ClusteringAccepted(
        clustering_id=clustering_id, job_id=start_activation(store, jobs, clustering_id)
    )


# -- parameter sweeps (Mason 2014 Sec. VII-A) ------------------------------------------------
@router.post(
    "/v1/maps/{map_id}/sweep",
    response_model=SweepAccepted,
    status_code=status.HTTP_202_ACCEPTED,
    responses=_ERRORS,
)
def sweep(
    map_id: MapPath, body: SweepIn, store: StoreDep, jobs: JobsDep, _: Operator
) -> SweepAccepted:
    """Choose the class thresholds from the map's labels (``POST /v1/labels``): the
    setting with the highest inter-instance recall at classwise precision >= 0.98, also
    trained on the time-ordered first 1..5 fifths. The result is a parameter set."""
    pid, job_id = start_sweep(store, jobs, map_id, body)
    return SweepAccepted(parameter_set_id=pid, job_id=job_id)


@router.get("/v1/parameter-sets", response_model=Page[ParameterSetPublic], responses=_ERRORS)
def list_parameter_sets(
    store: StoreDep,
    _: Operator,
    map_id: MapQuery = None,
    limit: LimitQuery = 50,
    cursor: IntCursorQuery = None,
) -> Page[ParameterSetPublic]:
    docs = store.parameter_sets.page(map_id=map_id, limit=limit, after=int_cursor(cursor))
    return Page[ParameterSetPublic](
        data=[d.to_public() for d in docs],
        count=len(docs),
        next_cursor=next_cursor([str(d.id) for d in docs], limit),
    )


def _parameter_set(store: Store, pid: int) -> ParameterSetDoc:
    doc = store.parameter_sets.get(pid)
    if doc is None:
        raise NotFound(f"parameter set {pid} not found", field="parameter_set_id")
    return doc


@router.get(
    "/v1/parameter-sets/{parameter_set_id}", response_model=ParameterSetPublic, responses=_ERRORS
)
def get_parameter_set(parameter_set_id: IdPath, store: StoreDep, _: Operator) -> ParameterSetPublic:
    return _parameter_set(store, parameter_set_id).to_public()


@router.post(
    "/v1/parameter-sets/{parameter_set_id}/activate",
    response_model=ClusteringAccepted,
    status_code=status.HTTP_202_ACCEPTED,
    responses=_ERRORS,
)
def activate_parameter_set(
    parameter_set_id: IdPath, store: StoreDep, jobs: JobsDep, _: Operator
) -> ClusteringAccepted:
    """Use a sweep's thresholds: they become the map's settings (new frames use them) and a
    ``graph`` recluster with them is computed and activated."""
    cid, job_id = start_parameter_set(store, jobs, parameter_set_id)
    return ClusteringAccepted(clustering_id=cid, job_id=job_id)
