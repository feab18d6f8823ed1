"""The association graph's stored records as their repositories read them: the evaluated
pairs (``edges``, Mason 2014 Sec. VI: every scored pair is kept, so reclustering with new
thresholds reuses the scores) and the cached ICP alignments (Sec. IV)."""

from __future__ import annotations

from typing import Any

import numpy as np
from pydantic import BaseModel, Field

from models.common import stored_fields


class EdgeDoc(BaseModel):
    """One evaluated pair: segments ``a`` (the newer) and ``b``, ``kind`` instance or class,
    whether it passed, and the scores the decision used."""

    kind: str
    a: str
    b: str
    passed: bool
    scores: dict[str, Any] = Field(default_factory=dict)

    @classmethod
    def from_mongo(cls, doc: dict[str, Any]) -> EdgeDoc:
        """Built without validation: reclustering reads every edge of a map."""
        return cls.model_construct(
            kind=doc["kind"],
            a=doc["a"],
            b=doc["b"],
            passed=bool(doc.get("passed")),
            scores=doc.get("scores") or {},
        )


class IcpAlignmentDoc(BaseModel):
    """The alignment of frame ``source`` onto ``target`` under the parameters ``params``:
    ``transform`` is the row-major 4x4 moving source's map-frame points onto target's."""

    source: str
    target: str
    params: str
    transform: list[float]
    fitness: float
    rmse: float
    accepted: bool
    seconds: float = 0.0
    computed_at: float | None = None

    @classmethod
    def from_mongo(cls, doc: dict[str, Any]) -> IcpAlignmentDoc:
        fields = stored_fields(doc, cls.model_fields)
        return cls(**{**fields, "accepted": bool(doc.get("accepted"))})

    def correction_for(self, frame_id: str) -> np.ndarray:
        """The 4x4 moving ``frame_id``'s map-frame points onto the pair's other frame's
        (the transform, inverted when ``frame_id`` was the target); the identity when the
        alignment was not accepted."""
        if not self.accepted:
            return np.eye(4)
        transform: np.ndarray = np.asarray(self.transform, np.float64).reshape(4, 4)
        return transform if self.source == frame_id else np.asarray(np.linalg.inv(transform))
