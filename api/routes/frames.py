"""``/v1/frames``: ingest (robot) and frame queries (operator)."""

from __future__ import annotations

from typing import Annotated, Any, Literal

from fastapi import APIRouter, Query, Request, Response
from starlette.concurrency import run_in_threadpool
from starlette.datastructures import UploadFile
from starlette.exceptions import HTTPException

from api.deps import IngestDep, JobsDep, Operator, Robot, RobotOrOperator, StoreDep, WorldDep
from api.errors import ApiError
from api.pagination import LimitQuery, next_cursor
from models.common import ID_PATTERN, ErrorResponse, Page
from models.frames import FrameAccepted, FramePublic, FrameState
from models.keys import Role
from models.world import SegmentPublic
from service import frame_jobs
from service.errors import Gone, NotFound, ValidationFailed

router = APIRouter(prefix="/v1/frames", tags=["frames"])

#: a frame's service id (a robot's own id, or ``<own id>~<robot id>``), or empty: the first
#: page
FRAME_CURSOR_PATTERN = f"^({ID_PATTERN[1:-1]}(~{ID_PATTERN[1:-1]})?)?$"

#: Largest ``meta`` part (JSON text) accepted.
MAX_META_BYTES = 64 * 1024

_MULTIPART_BODY: dict[str, Any] = {
    "requestBody": {
        "required": True,
        "content": {
            "multipart/form-data": {
                "schema": {
                    "type": "object",
                    "required": ["meta", "color", "depth"],
                    "additionalProperties": False,
                    "properties": {
                        "meta": {
                            "type": "string",
                            "description": "FrameMeta as JSON text (see the FrameMeta schema)",
                        },
                        "color": {
                            "type": "string",
                            "format": "binary",
                            "description": "PNG or JPEG, 8-bit RGB",
                        },
                        "depth": {
                            "type": "string",
                            "format": "binary",
                            "description": "16-bit PNG, depth_scale units per metre",
                        },
                    },
                }
            }
        },
    }
}

_ERRORS: dict[int | str, dict[str, Any]] = {
    s: {"model": ErrorResponse} for s in (400, 401, 403, 404, 409, 410, 413, 415, 422, 429)
}


async def _part(value: Any, name: str, *, file_only: bool) -> bytes:
    if value is None:
        raise ValidationFailed(f"missing multipart part {name!r}", field=name)
    if isinstance(value, UploadFile):
        return await value.read()
    if file_only:
        raise ValidationFailed(f"{name} must be sent as a file part", field=name)
    return str(value).encode("utf-8")


@router.post(
    "",
    status_code=202,
    response_model=FrameAccepted,
    responses=_ERRORS,
    openapi_extra=_MULTIPART_BODY,
    summary="Ingest one localized RGB-D frame",
)
async def ingest_frame(request: Request, ingest: IngestDep, key: Robot) -> FrameAccepted:
    """Validate the whole frame, store it and queue its processing; idempotent on
    ``meta.frame_id`` (same content: the first answer again; other content: 409)."""
    content_type = request.headers.get("content-type", "")
    if not content_type.startswith("multipart/form-data"):
        raise ApiError(415, "POST /v1/frames takes multipart/form-data", field="content-type")
    try:
        form = await request.form(max_files=3, max_fields=3, max_part_size=MAX_META_BYTES)
    except HTTPException as exc:  # the multipart body could not be read: say which part
        detail = str(exc.detail)
        field = "meta" if "maximum size" in detail else "content-type"
        raise ApiError(400, f"the multipart body: {detail}", field=field) from exc
    try:
        for name in ("meta", "color", "depth"):  # one of each: not the last one winning
            if len(form.getlist(name)) > 1:
                raise ValidationFailed(
                    f"{name} is given {len(form.getlist(name))} times; give it once", field=name
                )
        meta = await _part(form.get("meta"), "meta", file_only=False)
        color = await _part(form.get("color"), "color", file_only=True)
        depth = await _part(form.get("depth"), "depth", file_only=True)
    finally:
        await form.close()
    if len(meta) > MAX_META_BYTES:
        raise ValidationFailed(f"meta exceeds {MAX_META_BYTES} bytes", field="meta")
    return await run_in_threadpool(ingest.ingest, meta_raw=meta, color=color, depth=depth, key=key)


@router.get("", response_model=Page[FramePublic], responses={404: {"model": ErrorResponse}})
def list_frames(
    store: StoreDep,
    _: Operator,
    map_id: Annotated[str | None, Query(max_length=128)] = None,
    state: FrameState | None = None,
    limit: LimitQuery = 50,
    cursor: Annotated[
        str | None,
        Query(pattern=FRAME_CURSOR_PATTERN,
              description="next_cursor of the previous page: the last frame's id"),
    ] = None,
    order: Annotated[
        Literal["id", "newest"], Query(description="id order, or newest stamp first")
    ] = "id",
) -> Page[FramePublic]:
    if order == "newest":
        before = None
        if cursor:  # the page after the cursor's frame, by (stamp, id) descending
            after = store.frames.get(cursor)
            if after is None:
                raise NotFound(f"cursor: no frame {cursor!r}", field="cursor")
            before = (round(after.stamp.timestamp(), 3), after.id)
        docs = store.frames.newest(map_id=map_id, state=state, limit=limit, before=before)
        nxt = next_cursor([d.id for d in docs], limit)
    else:
        docs = store.frames.page(map_id=map_id, state=state, limit=limit, after=cursor or None)
        nxt = next_cursor([d.id for d in docs], limit)
    return Page[FramePublic](data=[d.to_public() for d in docs], count=len(docs), next_cursor=nxt)


#: ``?robot_id=``: read ``frame_id`` as that robot's own id of its frame (frame ids are
#: unique per robot; the service's id differs when another robot had used it first)
RobotQuery = Annotated[
    str | None,
    Query(pattern=ID_PATTERN, max_length=128,
          description="frame_id is this robot's own id of the frame"),
]  # fmt: skip


def _frame(store: Any, frame_id: str, robot_id: str | None = None) -> Any:
    """A frame by the service's id, or by a robot's own id of it."""
    if robot_id is not None:
        doc = store.frames.by_robot(robot_id, frame_id)
    else:
        doc = store.frames.get(frame_id)
    if doc is None:
        raise NotFound(f"frame {frame_id!r} not found", field="frame_id")
    return doc


def _kept_images(store: Any, frame_id: str, robot_id: str | None) -> Any:
    doc = _frame(store, frame_id, robot_id)
    if doc.images_dropped_at is not None:
        raise Gone(
            f"the images of frame {frame_id} were dropped at {doc.images_dropped_at.isoformat()} "
            "(skipped near a keyframe; OBJECTWORLD_SKIPPED_IMAGES_TTL_S)",
            field="frame_id",
        )
    return doc


@router.post("/{frame_id}/reprocess", response_model=FramePublic, responses=_ERRORS)
def reprocess_frame(
    frame_id: str, store: StoreDep, jobs: JobsDep, _: Operator, robot_id: RobotQuery = None
) -> FramePublic:
    """Queue a cancelled or failed frame's processing again (409 for other states)."""
    doc = _frame(store, frame_id, robot_id)
    frame_jobs.reprocess(store, jobs, doc.id)
    return _frame(store, doc.id).to_public()


@router.get("/{frame_id}", response_model=FramePublic, responses=_ERRORS)
def get_frame(
    frame_id: str, store: StoreDep, key: RobotOrOperator, robot_id: RobotQuery = None
) -> FramePublic:
    """Meta, stored image info and processing state of one frame. A robot key reads the
    frames it may post: a key bound to a robot, that robot's (so that a robot can wait
    for its frames to be processed), by the service's id or by its own."""
    bound = key.robot_id if key.role == Role.ROBOT else None
    if bound is not None:
        if robot_id not in (None, bound):
            raise NotFound(f"frame {frame_id!r} not found", field="frame_id")  # not its own
        doc = store.frames.by_robot(bound, frame_id) or store.frames.get(frame_id)
        if doc is None or doc.robot_id != bound:
            raise NotFound(f"frame {frame_id!r} not found", field="frame_id")  # not its own
        return doc.to_public()
    return _frame(store, frame_id, robot_id).to_public()


@router.get(
    "/{frame_id}/color",
    responses={200: {"content": {"image/png": {}, "image/jpeg": {}}}, **_ERRORS},
    response_class=Response,
)
def get_color(
    frame_id: str, store: StoreDep, _: Operator, robot_id: RobotQuery = None
) -> Response:
    """The colour image exactly as it was posted (410 once dropped: a skipped frame's, after
    its TTL)."""
    doc = _kept_images(store, frame_id, robot_id)
    return Response(store.blobs.get(doc.color_blob), media_type=f"image/{doc.color.format}")


@router.get(
    "/{frame_id}/depth",
    responses={200: {"content": {"image/png": {}}}, **_ERRORS},
    response_class=Response,
)
def get_depth(
    frame_id: str, store: StoreDep, _: Operator, robot_id: RobotQuery = None
) -> Response:
    """The 16-bit depth PNG exactly as it was posted (410 once dropped)."""
    doc = _kept_images(store, frame_id, robot_id)
    return Response(store.blobs.get(doc.depth_blob), media_type="image/png")


@router.get("/{frame_id}/segments", response_model=Page[SegmentPublic], responses=_ERRORS)
def get_frame_segments(
    frame_id: str, world: WorldDep, store: StoreDep, _: Operator, robot_id: RobotQuery = None
) -> Page[SegmentPublic]:
    """Segments found in the frame, with pixel boxes and run-length masks."""
    if robot_id is not None:
        frame_id = _frame(store, frame_id, robot_id).id
    found = world.frame_segments(frame_id)
    return Page[SegmentPublic](data=found, count=len(found))
