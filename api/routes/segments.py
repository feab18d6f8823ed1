"""``/v1/segments``: one segment, its colour crop and its points."""

from __future__ import annotations

import zlib
from typing import Any

from fastapi import APIRouter, Response

from api.deps import Operator, StoreDep, WorldDep
from models.common import ErrorResponse
from models.segments import SegmentDoc
from models.world import SegmentPublic
from service.errors import NotFound

router = APIRouter(prefix="/v1/segments", tags=["segments"])
_ERRORS: dict[int | str, dict[str, Any]] = {s: {"model": ErrorResponse} for s in (401, 403, 404)}


def _doc(store: StoreDep, segment_id: str) -> SegmentDoc:
    doc = store.segments.get(segment_id)
    if doc is None:
        raise NotFound(f"segment {segment_id!r} not found", field="segment_id")
    return doc


@router.get("/{segment_id}", response_model=SegmentPublic, responses=_ERRORS)
def get_segment(segment_id: str, world: WorldDep, _: Operator) -> SegmentPublic:
    return world.segment(segment_id)


@router.get(
    "/{segment_id}/crop.png",
    response_class=Response,
    responses={200: {"content": {"image/png": {}}}, **_ERRORS},
)
def get_crop(segment_id: str, store: StoreDep, _: Operator) -> Response:
    """The segment's colour crop; transparent outside its mask (RGBA PNG)."""
    return Response(bytes(_doc(store, segment_id).crop_png), media_type="image/png")


@router.get(
    "/{segment_id}/points.ply",
    response_class=Response,
    responses={200: {"content": {"application/x-ply": {}}}, **_ERRORS},
)
def get_points(segment_id: str, store: StoreDep, _: Operator) -> Response:
    """Map-frame coloured points (5 mm voxel sample) as a binary PLY, readable by Open3D."""
    return Response(
        zlib.decompress(bytes(_doc(store, segment_id).ply)), media_type="application/x-ply"
    )
