"""Batch reclustering on the wire: recluster requests, clustering versions, labels, sweeps
and parameter sets (issue 5; Mason 2014 Sec. VII, Mason 2012 Sec. VIII)."""

from __future__ import annotations

from datetime import datetime
from enum import StrEnum
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, Strict, model_validator

from models.clock import from_optional_ts, from_ts
from models.common import Flag, StrictModel, stored_fields


class Algorithm(StrEnum):
    GRAPH = "graph"  # components of the stored edges under (H, V, F)
    DP_WORDS = "dp-words"  # Mason 2012's DP tracker over visual words
    KMEANS_WORDS = "kmeans-words"  # Mason 2012's K-means baseline (needs k)
    INCREMENTAL = "incremental"  # a snapshot of the incremental graph (made on activation)


class ClusteringState(StrEnum):
    QUEUED = "queued"
    COMPUTING = "computing"
    READY = "ready"  # computed, not active
    ACTIVE = "active"
    INACTIVE = "inactive"  # was active, replaced by another
    FAILED = "failed"


class GraphParams(StrictModel):
    """``graph`` thresholds (Mason 2014 Sec. VI-B); unset ones come from the map settings."""

    histogram: Annotated[float, Strict(), Field(ge=0, le=1)] | None = None
    dimension_ratio: Annotated[float, Strict(), Field(ge=0, le=1)] | None = None
    vfh: Annotated[float, Strict(), Field(ge=0, le=10_000)] | None = None
    #: how instances join into classes (worker.decisions): "single", the paper's connected
    #: components; "average", two groups join when at least min_support of the class pairs
    #: scored between them pass; unset: as the map's class_min_support has the worker do
    linkage: Literal["single", "average"] | None = None
    min_support: Annotated[float, Strict(), Field(gt=0, le=1)] | None = None


class DpWordsParams(StrictModel):
    """Mason 2012 Sec. VIII: alpha = 9, theta = 100, 5000 scans, W = 250 visual words."""

    alpha: Annotated[float, Strict(), Field(gt=0, le=1e6)] = 9.0
    theta: Annotated[float, Strict(), Field(gt=0, le=1e6)] = 100.0
    n_scans: Annotated[int, Field(ge=1, le=100_000)] = 5000
    burn_in: Annotated[int, Field(ge=0)] | None = None
    words: Annotated[int, Field(ge=2, le=5000)] = 250
    seed: int = 0
    prior_weight: Literal["words", "segments"] = "words"


class KMeansWordsParams(StrictModel):
    k: Annotated[int, Field(ge=1, le=100_000)]
    words: Annotated[int, Field(ge=2, le=5000)] = 250
    seed: int = 0


PARAMS_BY_ALGORITHM: dict[str, type[StrictModel]] = {
    Algorithm.GRAPH.value: GraphParams,
    Algorithm.DP_WORDS.value: DpWordsParams,
    Algorithm.KMEANS_WORDS.value: KMeansWordsParams,
}


class RequestedAlgorithm(StrEnum):
    """The algorithms a recluster request may name (``incremental`` is made on activation)."""

    GRAPH = Algorithm.GRAPH.value
    DP_WORDS = Algorithm.DP_WORDS.value
    KMEANS_WORDS = Algorithm.KMEANS_WORDS.value


def _params_by_algorithm(schema: dict[str, Any]) -> None:
    """State in the schema what ``_check`` requires: ``params`` is the named algorithm's
    parameter object (``graph`` when no algorithm is named)."""
    branches: list[dict[str, Any]] = []
    for name, model in PARAMS_BY_ALGORITHM.items():
        params = model.model_json_schema()
        named: dict[str, Any] = {
            "properties": {"algorithm": {"const": name}, "params": params},
            "required": ["algorithm", *(["params"] if params.get("required") else [])],
        }
        branches.append(named)
        if name == RequestedAlgorithm.GRAPH.value:
            branches.append({"not": {"required": ["algorithm"]}, "properties": {"params": params}})
    schema["anyOf"] = branches


class ReclusterIn(StrictModel):
    """``POST /v1/maps/{map}/recluster``."""

    model_config = ConfigDict(json_schema_extra=_params_by_algorithm)

    algorithm: RequestedAlgorithm = RequestedAlgorithm.GRAPH
    params: dict[str, Any] = Field(
        default_factory=dict, description="the algorithm's parameters (see anyOf)"
    )
    start: datetime | None = Field(default=None, alias="from")
    end: datetime | None = Field(default=None, alias="to")
    activate: Flag = Field(default=False, description="activate the result when computed")

    @model_validator(mode="after")
    def _check(self) -> ReclusterIn:
        self.params = PARAMS_BY_ALGORITHM[self.algorithm.value](**self.params).model_dump(
            exclude_none=True
        )
        if self.start and self.end and self.end < self.start:
            raise ValueError("'to' is before 'from'")
        return self


class ClusteringAccepted(BaseModel):
    clustering_id: int
    job_id: str


class ClusteringPublic(BaseModel):
    clustering_id: int
    map_id: str
    algorithm: str
    params: dict[str, Any]
    state: ClusteringState
    input: dict[str, Any] = Field(description="time window and segment count")
    metrics: dict[str, Any] = Field(default_factory=dict)
    diff: dict[str, Any] = Field(
        default_factory=dict, description="against the clustering active when it was computed"
    )
    job_id: str | None = None
    error: str | None = None
    created_at: datetime
    computed_at: datetime | None = None
    activated_at: datetime | None = None


class LabelIn(StrictModel):
    """Ground truth for one segment: the physical object it shows and the object's class."""

    segment_id: Annotated[str, Field(min_length=1, max_length=200)]
    object: Annotated[str, Field(min_length=1, max_length=200)]
    class_: Annotated[str, Field(min_length=1, max_length=200, alias="class")]


class LabelsIn(StrictModel):
    """``POST /v1/labels``."""

    labels: Annotated[list[LabelIn], Field(min_length=1, max_length=100_000)]


class LabelsStored(BaseModel):
    stored: int


class LabelPublic(BaseModel):
    segment_id: str
    map_id: str
    object: str
    class_: str = Field(alias="class", serialization_alias="class")
    labelled_at: datetime

    model_config = {"populate_by_name": True}


class SweepIn(StrictModel):
    """``POST /v1/maps/{map}/sweep``: grid steps (the paper's by default: H 0.01..0.55 by
    0.01, V 0.5..1 by 0.01, F 1..300 by 10) and the precision floor."""

    histogram_step: Annotated[float, Strict(), Field(gt=0, le=0.54)] = 0.01
    dimension_ratio_step: Annotated[float, Strict(), Field(gt=0, le=0.5)] = 0.01
    vfh_step: Annotated[float, Strict(), Field(gt=0, le=299)] = 10.0
    min_precision: Annotated[float, Strict(), Field(ge=0, le=1)] = 0.98
    fifths: Flag = Field(default=True, description="also train on the first 1..5 fifths")


class SweepAccepted(BaseModel):
    parameter_set_id: int
    job_id: str


class ParameterSetPublic(BaseModel):
    parameter_set_id: int
    map_id: str
    state: str  # queued, computing, ready, active, inactive, failed, no_solution
    histogram: float | None = None
    dimension_ratio: float | None = None
    vfh: float | None = None
    metrics: dict[str, Any] = Field(default_factory=dict)
    job_id: str | None = None
    error: str | None = None
    created_at: datetime
    computed_at: datetime | None = None
    activated_at: datetime | None = None


class ClusteringDoc(BaseModel):
    """A ``clusterings`` document as the repository reads it (``service/store/
    clusterings.py``): times in epoch seconds, ``input`` the window in epoch seconds and
    the segment count."""

    id: int
    map_id: str
    algorithm: str
    params: dict[str, Any] = Field(default_factory=dict)
    state: ClusteringState
    input: dict[str, Any] = Field(default_factory=dict)
    metrics: dict[str, Any] = Field(default_factory=dict)
    diff: dict[str, Any] = Field(default_factory=dict)
    job_id: str | None = None
    error: str | None = None
    created_at: float
    computed_at: float | None = None
    activated_at: float | None = None
    #: the segment -> (instance, class) labels it computed, and those it had when it was
    #: last active ("ids": the labels are the ids themselves)
    assignment_blob: str | None = None
    activated_blob: str | None = None
    label_kind: str | None = None

    @classmethod
    def from_mongo(cls, doc: dict[str, Any]) -> ClusteringDoc:
        fields = stored_fields(doc, cls.model_fields)
        return cls(id=int(doc["_id"]), **fields)

    def to_public(self) -> ClusteringPublic:
        window = dict(self.input)
        for key in ("from", "to"):
            if window.get(key) is not None:
                window[key] = from_ts(window[key]).isoformat()
        return ClusteringPublic(
            clustering_id=self.id,
            map_id=self.map_id,
            algorithm=self.algorithm,
            params=self.params,
            state=self.state,
            input=window,
            metrics=self.metrics,
            diff=self.diff,
            job_id=self.job_id,
            error=self.error,
            created_at=from_ts(self.created_at),
            computed_at=from_optional_ts(self.computed_at),
            activated_at=from_optional_ts(self.activated_at),
        )


class ParameterSetDoc(BaseModel):
    """A ``parameter_sets`` document as the repository reads it; ``request`` the sweep's
    body."""

    id: int
    map_id: str
    state: str  # queued, computing, ready, active, inactive, failed, no_solution
    histogram: float | None = None
    dimension_ratio: float | None = None
    vfh: float | None = None
    metrics: dict[str, Any] = Field(default_factory=dict)
    request: dict[str, Any] = Field(default_factory=dict)
    job_id: str | None = None
    error: str | None = None
    created_at: float
    computed_at: float | None = None
    activated_at: float | None = None

    @classmethod
    def from_mongo(cls, doc: dict[str, Any]) -> ParameterSetDoc:
        fields = stored_fields(doc, cls.model_fields)
        return cls(id=int(doc["_id"]), **fields)

    def to_public(self) -> ParameterSetPublic:
        return ParameterSetPublic(
            parameter_set_id=self.id,
            map_id=self.map_id,
            state=self.state,
            histogram=self.histogram,
            dimension_ratio=self.dimension_ratio,
            vfh=self.vfh,
            metrics=self.metrics,
            job_id=self.job_id,
            error=self.error,
            created_at=from_ts(self.created_at),
            computed_at=from_optional_ts(self.computed_at),
            activated_at=from_optional_ts(self.activated_at),
        )


class ArtifactDoc(BaseModel):
    """An ``artifacts`` document: a batch job's versioned product (``kind`` "vocabulary")
    stored as a blob, with the fields its maker gave."""

    model_config = ConfigDict(extra="allow")

    id: int
    kind: str
    blob: str
    size: int
    created_at: float

    @classmethod
    def from_mongo(cls, doc: dict[str, Any]) -> ArtifactDoc:
        fields = {k: v for k, v in doc.items() if k not in ("_id", "seq")}
        return cls(id=int(doc["_id"]), **fields)
