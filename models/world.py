"""The discovered world: segments, planes, instances, classes, sightings, regions, map
settings. Public (wire) schemas, and the stored planes, instances and classes as their
repositories read them."""

from __future__ import annotations

from dataclasses import dataclass, fields, replace
from datetime import datetime
from typing import Annotated, Any, Literal

from pydantic import BaseModel, Field, Strict

from models.common import FiniteFloat, Flag, StrictModel, Vec3, stored_fields


class MaskRle(BaseModel):
    """Row-major run lengths inside ``box`` (u0, v0, u1, v1; exclusive ends), zeros first."""

    box: list[int]
    counts: list[int]


class Dims(BaseModel):
    """Height above the supporting plane; width >= depth of the smallest footprint rectangle;
    voxelised volume (m^3)."""

    height: float
    width: float
    depth: float
    volume: float
    yaw_deg: float


class SegmentPublic(BaseModel):
    segment_id: str
    frame_id: str
    map_id: str
    stamp: datetime
    plane_id: int
    pixel_box: list[int]
    pixel_count: int
    mask: MaskRle
    centroid: Vec3
    #: where this sighting puts the object: the centroid of its voxels fused with those of
    #: the earlier views it matched (worker.association.fused_position); the centroid
    #: until the segment is associated
    position: Vec3
    aabb_min: Vec3
    aabb_max: Vec3
    dims: Dims
    view_depth_m: float
    voxel_count: int
    flatness: float | None = None  # worker/sides.py: >= the map's split is flat-sided
    instance_id: int | None
    class_id: int | None
    region: str | None = None


class Position(BaseModel):
    x: float
    y: float
    z: float


class Sighting(BaseModel):
    """One observation of an instance: a segment in a frame."""

    stamp: datetime
    map_id: str
    position: Position
    plane_id: int | None
    region: str | None = None
    frame_id: str
    segment_id: str
    instance_id: int | None = None


class LastSeen(Sighting):
    """``.../last-seen``: the latest sighting; ``resolved_from`` when the id asked for was
    merged into this one."""

    class_id: int | None = None
    resolved_from: int | None = None


class InstancePublic(BaseModel):
    instance_id: int
    map_id: str
    class_id: int | None
    sightings: int
    first_seen: Sighting | None
    last_seen: Sighting | None
    aliases: list[int] = Field(default_factory=list)
    resolved_from: int | None = None


class ClassPublic(BaseModel):
    class_id: int
    instance_ids: list[int]
    instance_count: int
    sightings: int
    exemplar_segment_ids: list[str]
    first_seen: Sighting | None
    last_seen: Sighting | None
    aliases: list[int] = Field(default_factory=list)
    resolved_from: int | None = None


class PlanePublic(BaseModel):
    """A supporting plane: at ``height`` over ``anchor`` (x, y), tilted to ``normal``
    (planes stored before anchors were kept are level: ``anchor`` null)."""

    plane_id: int
    map_id: str
    height: float
    anchor: list[float] | None = None
    normal: Vec3
    hull: list[list[float]]
    area: float
    is_floor: bool
    observations: int


@dataclass(slots=True)
class ObjectDoc:
    """An ``instances`` or ``classes`` document as its repository reads it (``service/
    store/objects.py``): ``alias_of`` is 0 on a live id, else the id it was merged into;
    ``first_seen`` / ``last_seen`` are stored sightings (stamps in epoch seconds). Only
    instances carry ``map_id``, ``class_id`` and their views' ``height_views`` ((height,
    view depth) pairs, ``worker.decisions.consensus_height``). A dataclass, not a pydantic
    model: a map view reads thousands, and 5,007 took 106 ms to validate and 45 ms to
    construct as models, against a few as dataclasses."""

    id: int
    seq: int
    created_at: float
    first_seen: dict[str, Any]
    last_seen: dict[str, Any]
    alias_of: int = 0
    sightings: int = 0
    map_id: str | None = None
    class_id: int | None = None
    height_views: list[list[float]] | None = None
    merged_at: float | None = None

    @classmethod
    def from_mongo(cls, doc: dict[str, Any]) -> ObjectDoc:
        """The model of a stored document (the repository wrote it: not validated)."""
        fields = stored_fields(doc, _OBJECT_FIELDS)
        return cls(**{"seq": doc["_id"], **fields, "id": int(doc["_id"])})

    def to_mongo(self) -> dict[str, Any]:
        """The stored document (fields an object of this kind does not have left out)."""
        out: dict[str, Any] = {"_id": self.id}
        for name in _OBJECT_FIELD_NAMES[1:]:  # after id
            value = getattr(self, name)
            if value is not None:
                out[name] = value
        return out

    def but(self, **changes: Any) -> ObjectDoc:
        """A copy with ``changes`` (the fields shared, as ``dataclasses.replace``)."""
        return replace(self, **changes)


_OBJECT_FIELD_NAMES = tuple(f.name for f in fields(ObjectDoc))
_OBJECT_FIELDS = frozenset(_OBJECT_FIELD_NAMES)


class PlaneDoc(BaseModel):
    """A ``planes`` document as the repository reads and writes it (``service/store/
    planes.py``): ``support`` is the number of points that voted for it, ``hull`` its
    convex hull in the map's x-y plane."""

    id: int
    height: float
    anchor: list[float] | None = None
    normal: list[float]
    hull: list[list[float]]
    area: float
    support: int
    observations: int = 1
    is_floor: bool = False

    @classmethod
    def from_mongo(cls, doc: dict[str, Any]) -> PlaneDoc:
        fields = stored_fields(doc, cls.model_fields)
        return cls(**{**fields, "id": int(doc["_id"]), "is_floor": bool(doc.get("is_floor"))})

    def to_public(self, map_id: str) -> PlanePublic:
        x, y, z = self.normal
        return PlanePublic(
            plane_id=self.id,
            map_id=map_id,
            height=self.height,
            anchor=self.anchor,
            normal=Vec3(x=x, y=y, z=z),
            hull=self.hull,
            area=self.area,
            is_floor=self.is_floor,
            observations=self.observations,
        )


class RegionIn(StrictModel):
    """A named region of a map: a polygon in the map frame's x-y plane, e.g. a table top."""

    polygon: Annotated[
        list[Annotated[list[FiniteFloat], Field(min_length=2, max_length=2)]],
        Field(min_length=3, max_length=1000, description="[x, y] points in metres"),
    ]
    z_min: FiniteFloat | None = None
    z_max: FiniteFloat | None = None


class RegionPublic(BaseModel):
    map_id: str
    name: str
    polygon: list[list[float]]
    z_min: float | None = None
    z_max: float | None = None


class MapSettings(StrictModel):
    """Per-map parameters of the pipeline (defaults from Mason 2014 Sec. VII-A)."""

    floor_z_m: FiniteFloat | None = Field(
        default=0.0, description="height of the floor in the map frame; null: no floor"
    )
    floor_tolerance_m: Annotated[float, Strict(), Field(ge=0, le=1.0)] = 0.15
    histogram_threshold: Annotated[float, Strict(), Field(ge=0, le=1.0)] = 0.21
    dimension_ratio_threshold: Annotated[float, Strict(), Field(ge=0, le=1.0)] = 0.84
    vfh_threshold: Annotated[float, Strict(), Field(ge=0, le=1000.0)] = 121.0
    side_flatness_split: Annotated[float, Strict(), Field(ge=0, le=1.0)] | None = Field(
        default=0.425,
        description=(
            "class pairs of a flat-sided and a round segment are not compared (side-normal "
            "directions, worker/sides.py; not in Mason 2014); null: the paper's three tests only"
        ),
    )
    class_min_support: Annotated[float, Strict(), Field(gt=0, le=1.0)] | None = Field(
        default=None,
        description=(
            "null: a segment joins every class one of its class pairs passes with (single "
            "linkage, Mason 2014); a share: only classes, and merges, that this share of the "
            "pairs compared between them pass (average linkage, worker/decisions.py)"
        ),
    )
    keyframes: Literal["auto", "all"] = Field(
        default="auto",
        description=(
            "auto: a frame is processed when its robot moved keyframe_distance_m or turned "
            "keyframe_angle_deg since its last processed frame in this map, or "
            "keyframe_interval_s passed, or when its "
            "depth disagrees with what that frame predicts; else it is skipped "
            "(service/keyframe_rule.py); all: every frame is processed"
        ),
    )
    keyframe_distance_m: Annotated[float, Strict(), Field(ge=0, le=100.0)] = 0.05
    keyframe_angle_deg: Annotated[float, Strict(), Field(ge=0, le=180.0)] = 5.0
    keyframe_interval_s: Annotated[float, Strict(), Field(ge=0, le=86400.0)] = Field(
        default=10.0, description="a frame this long after its robot's last keyframe is one"
    )
    keyframe_depth_share: Annotated[float, Strict(), Field(ge=0, le=1.0)] = Field(
        default=0.001,
        description=(
            "share of the depth cells compared with the last keyframe that may disagree "
            "beyond the sensor's noise before a frame counts as changed (0.001: an object "
            "of 10 cm at 2 m, service/keyframe_rule.py)"
        ),
    )
    disappearance: Flag = Field(
        default=True,
        description=(
            "keep the map's sparse feature map and find what went away with it (Mason 2012, "
            "worker/feature_map.py); false: changes come from the instance graph alone"
        ),
    )
    feature_stability_k: Annotated[int, Field(ge=1, le=50)] = Field(
        default=3,
        description=(
            "looks in a row a feature cluster must be observed to enter the feature map, and "
            "missed (its place seen through) to count as gone (Mason 2012's k; see README)"
        ),
    )


class MapPublic(BaseModel):
    map_id: str
    created_at: datetime | None = None
    settings: MapSettings
    #: the stamps of the map's first and last frame (null: no frame yet)
    first_stamp: datetime | None = None
    last_stamp: datetime | None = None


class ObjectAt(BaseModel):
    """Where an instance was at a time: its last sighting at or before that time."""

    instance_id: int
    class_id: int | None
    sighting: Sighting


class ObjectsAtPublic(BaseModel):
    map_id: str
    at: datetime
    data: list[ObjectAt]
    count: int


class Change(BaseModel):
    kind: str  # appeared | disappeared | moved
    #: the instance; null for a disappearance whose segments overlap no known instance
    instance_id: int | None
    class_id: int | None
    before: Sighting | None = None  # disappeared, moved: the last sighting before ``from``
    after: Sighting | None = None  # appeared, moved: the first sighting after ``from``
    new_instance_id: int | None = None  # moved: the instance at the new place
    #: what found it: ``graph`` (an instance not seen again where its place was looked at)
    #: or ``disappearance`` (features that should have been seen and were not, Mason 2012)
    method: Literal["graph", "disappearance"] = "graph"
    #: disappearance: the feature-map event (``GET /v1/maps/{map}/feature-events``)
    event_id: str | None = None
    #: both methods reported it (the fused answer)
    confirmed: bool = False


class FeatureSegment(BaseModel):
    """A segment the backtracking segmenter cut in an earlier frame (Mason 2012 Sec. VI)."""

    frame_id: str
    stamp: datetime
    box: tuple[int, int, int, int]  # u0, v0, u1, v1 (exclusive ends), pixels
    mask: MaskRle
    pixels: int
    centroid: Vec3  # map frame
    clusters: int  # disappeared feature clusters that seeded it
    instance_id: int | None = None  # the pipeline's instance it overlaps, if any


class FeatureEventPublic(BaseModel):
    """Something the feature map says went away (``disappeared``): its clusters stopped being
    seen where the camera saw through their place, k looks in a row (Mason 2012 Sec. V),
    and the segments it was cut from in the frames that had seen it (Sec. VI)."""

    event_id: str
    map_id: str
    kind: Literal["disappeared", "appeared"]
    method: Literal["disappearance"] = "disappearance"
    noticed_at: datetime  # stamp of the frame that made it sure
    noticed_frame: str
    last_seen: datetime | None  # the latest earlier frame it was cut from
    position: Vec3
    clusters: list[int]
    segments: list[FeatureSegment]
    instance_id: int | None = None
    class_id: int | None = None


class FeatureEvent(FeatureEventPublic):
    """A ``feature_events`` document as stored."""

    model_config = {"populate_by_name": True}

    event_id: str = Field(alias="_id")

    @property
    def id(self) -> str:
        return self.event_id

    def to_public(self) -> FeatureEventPublic:
        return FeatureEventPublic(**self.model_dump())


class FeatureEventsPublic(BaseModel):
    map_id: str
    data: list[FeatureEventPublic]
    count: int


class ChangesPublic(BaseModel):
    map_id: str
    from_: datetime = Field(alias="from")
    to: datetime
    data: list[Change]
    count: int

    model_config = {"populate_by_name": True}
