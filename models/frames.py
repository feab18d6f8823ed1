"""Frame contract (robot -> service) and what the service answers about frames."""

from __future__ import annotations

import math
from datetime import UTC, datetime
from enum import StrEnum
from typing import Annotated, Any, NamedTuple

from pydantic import BaseModel, ConfigDict, Field, Strict, field_validator

from models.common import ClientId, FiniteFloat, Intrinsics, Pose, StrictModel, Vec3

#: Stamps outside this window are almost certainly a unit error (ms or ns sent as seconds).
MIN_STAMP = datetime(1990, 1, 1, tzinfo=UTC)
MAX_STAMP = datetime(2200, 1, 1, tzinfo=UTC)


def parse_stamp(value: Any) -> datetime:
    """RFC 3339 string with an offset, or float seconds since the epoch -> aware UTC datetime."""
    if isinstance(value, bool):
        raise ValueError("stamp must be an RFC 3339 string or seconds since the epoch")
    if isinstance(value, int | float):
        if not math.isfinite(value):
            raise ValueError("stamp must be finite")
        if not MIN_STAMP.timestamp() <= value < MAX_STAMP.timestamp():  # before it overflows
            raise ValueError(f"stamp {value!r} s is outside 1990..2200 (unit error?)")
        stamp = datetime.fromtimestamp(float(value), tz=UTC)
    elif isinstance(value, datetime):
        stamp = value
    elif isinstance(value, str):
        try:
            stamp = datetime.fromisoformat(value.strip())
        except ValueError as exc:
            raise ValueError(f"stamp {value!r} is not RFC 3339") from exc
    else:
        raise ValueError("stamp must be an RFC 3339 string or seconds since the epoch")
    if stamp.tzinfo is None:
        raise ValueError("stamp must carry a UTC offset (RFC 3339), e.g. 2026-12-14T10:31:07Z")
    stamp = stamp.astimezone(UTC)
    if not (MIN_STAMP <= stamp < MAX_STAMP):
        raise ValueError(f"stamp {stamp.isoformat()} is outside 1990..2200 (unit error?)")
    return stamp


class FrameMeta(StrictModel):
    """The ``meta`` part of ``POST /v1/frames``."""

    robot_id: ClientId
    map_id: ClientId
    frame_id: ClientId | None = Field(
        default=None,
        description=(
            "the robot's own id of the frame: idempotency key, unique per robot, and the "
            "frame's id in the service unless another robot had used it first"
        ),
    )
    stamp: datetime = Field(description="UTC, RFC 3339 string or float seconds since the epoch")
    intrinsics: Intrinsics
    depth_scale: Annotated[float, Strict(), Field(gt=0, le=1e6, allow_inf_nan=False)] = Field(
        default=1000.0, description="depth image units per metre (1000 = millimetres)"
    )
    pose: Pose
    pose_covariance: list[FiniteFloat] | None = Field(
        default=None, min_length=36, max_length=36, description="6x6 row-major, optional"
    )

    @field_validator("stamp", mode="before")
    @classmethod
    def _stamp(cls, value: Any) -> datetime:
        return parse_stamp(value)


class FrameState(StrEnum):
    QUEUED = "queued"
    PROCESSING = "processing"
    PROCESSED = "processed"
    FAILED = "failed"
    CANCELLED = "cancelled"  # its job was cancelled; reprocess or re-POST queues it again
    SKIPPED = "skipped"  # near a keyframe of its robot (the map's ``keyframes: auto``)


class KeyframeDecision(BaseModel):
    """Why a frame was processed or skipped (service/keyframe_rule.py), with what it was compared
    with: the robot's last keyframe in the map, how far the camera moved and turned since,
    and the share of depth cells that disagreed with that keyframe's prediction."""

    processed: bool
    reason: str
    near_frame_id: str | None = None
    moved_m: float | None = None
    turned_deg: float | None = None
    depth_changed: float | None = None


class FrameAccepted(BaseModel):
    """``202`` answer of ``POST /v1/frames``."""

    #: the service's id of the frame (``meta.frame_id`` unless another robot used it first)
    frame_id: str
    client_frame_id: str | None = None
    #: null: the frame was skipped near a keyframe at ingest and needs no processing
    job_id: str | None
    state: FrameState = FrameState.QUEUED
    keyframe: KeyframeDecision | None = None


class ImageInfo(BaseModel):
    format: str
    bytes: int
    sha256: str
    width: int
    height: int


class FrameSummary(BaseModel):
    """What processing found in the frame."""

    point_count: int
    bbox_min: Vec3 | None = None
    bbox_max: Vec3 | None = None
    plane_ids: list[int] = Field(default_factory=list)
    segment_ids: list[str] = Field(default_factory=list)
    icp_runs: int = 0
    icp_cache_hits: int = 0
    #: of ``icp_runs``, those the feature-map stage had made already (``FrameAlignments``)
    icp_shared: int = 0
    timings_ms: dict[str, float] = Field(default_factory=dict)
    #: CPU time of the job's thread, start to summary; the rest of its wall time it waited
    #: (for the database, the map lock). None: processed before this was recorded.
    cpu_ms: float | None = None


class FramePublic(BaseModel):
    """``GET /v1/frames/{id}``: meta, stored images and processing state."""

    frame_id: str
    robot_id: str
    #: the robot's own id of the frame (frame ids are unique per robot; ``frame_id`` is the
    #: service's, the same unless another robot had used that id first)
    client_frame_id: str | None = None
    map_id: str
    stamp: datetime
    received_at: datetime
    intrinsics: Intrinsics
    depth_scale: float
    pose: Pose
    pose_covariance: list[float] | None = None
    color: ImageInfo
    depth: ImageInfo
    state: FrameState
    job_id: str | None  # null: skipped near a keyframe at ingest, never queued
    processed_at: datetime | None = None
    error: str | None = None
    summary: FrameSummary | None = None
    #: null: not decided yet, or the map processes every frame (``keyframes: all``)
    keyframe: KeyframeDecision | None = None
    #: when its raw images were dropped (a skipped frame, after the TTL); null: kept
    images_dropped_at: datetime | None = None


def scoped_frame_id(client_frame_id: str, robot_id: str) -> str:
    """The service's id of a robot's frame whose own id another robot used first: ``~`` is
    outside the client id pattern, so this never equals a robot's own id."""
    return f"{client_frame_id}~{robot_id}"


class FrameDoc(BaseModel):
    """A ``frames`` document as stored."""

    model_config = ConfigDict(populate_by_name=True)

    id: str = Field(alias="_id")
    robot_id: str
    #: the robot's own id of the frame (unique with robot_id): ``id`` when that was free,
    #: else ``scoped_frame_id``'s; the service's id when the robot gave none
    client_frame_id: str | None = None
    map_id: str
    stamp: datetime
    received_at: datetime
    intrinsics: Intrinsics
    depth_scale: float
    pose: Pose
    pose_covariance: list[float] | None = None
    color: ImageInfo
    depth: ImageInfo
    color_blob: str
    depth_blob: str
    content_hash: str
    job_id: str | None
    state: FrameState
    processed_at: datetime | None = None
    error: str | None = None
    summary: FrameSummary | None = None
    keyframe: KeyframeDecision | None = None
    images_until: datetime | None = None  # a skipped frame's images are dropped after this
    images_dropped_at: datetime | None = None
    icp_cloud_blob: str | None = None  # downsampled map-frame cloud for ICP against it
    features_done: bool = False  # folded into the map's feature map (Mason 2012)

    def to_mongo(self) -> dict[str, Any]:
        return self.model_dump(by_alias=True, mode="python")

    def to_public(self) -> FramePublic:
        data = self.model_dump(
            exclude={
                "id", "color_blob", "depth_blob", "content_hash", "icp_cloud_blob", "images_until",
                "features_done",
            }
        )
        return FramePublic(frame_id=self.id, **data)


class UnfinishedFrame(NamedTuple):
    """A queued or processing frame another frame of its map waits for (``service/store/
    frames.py::unfinished_before``): its id, its job and its stamp (epoch seconds)."""

    id: str
    job_id: str
    stamp: float
