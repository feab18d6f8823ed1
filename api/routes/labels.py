"""``/v1/labels``: operator ground truth for segments (the object each shows and its
class), used by parameter sweeps and by clustering metrics (Mason 2014 Sec. VII)."""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, Query

from api.deps import Operator, StoreDep
from api.pagination import CursorQuery, LimitQuery, next_cursor
from models.clustering import LabelPublic, LabelsIn, LabelsStored
from models.common import ID_PATTERN, ErrorResponse, Page
from service.errors import NotFound, ValidationFailed

router = APIRouter(prefix="/v1/labels", tags=["labels"])
_ERRORS: dict[int | str, dict[str, Any]] = {
    s: {"model": ErrorResponse} for s in (401, 403, 404, 422)
}


@router.post("", response_model=LabelsStored, responses=_ERRORS)
def post_labels(body: LabelsIn, store: StoreDep, _: Operator) -> LabelsStored:
    """Label segments; a segment labelled again keeps the newest label. All segments must
    exist, or nothing is stored."""
    ids = [label.segment_id for label in body.labels]
    if len(set(ids)) != len(ids):
        raise ValidationFailed("a segment is labelled twice in one request", field="labels")
    found = {d.id: d.map_id for d in store.segments.many(ids, ("map_id",))}
    for k, sid in enumerate(ids):
        if sid not in found:
            raise NotFound(f"segment {sid!r} not found", field=f"labels[{k}].segment_id")
    rows = [(x.segment_id, found[x.segment_id], x.object, x.class_) for x in body.labels]
    return LabelsStored(stored=store.labels.put_many(rows))


@router.get("", response_model=Page[LabelPublic], responses=_ERRORS)
def list_labels(
    store: StoreDep,
    _: Operator,
    map_id: Annotated[str | None, Query(pattern=ID_PATTERN, max_length=128)] = None,
    limit: LimitQuery = 50,
    cursor: CursorQuery = None,
) -> Page[LabelPublic]:
    data = store.labels.page(map_id=map_id, limit=limit, after=cursor or None)
    return Page[LabelPublic](
        data=data, count=len(data), next_cursor=next_cursor([d.segment_id for d in data], limit)
    )
