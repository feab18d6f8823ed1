"""A stored segment as its repository reads it (``service/store/segments.py``): the light
document of ``segments`` (read through one graph slot), with the descriptors of
``segment_descriptors`` joined in where a read asked for them.

Built without validation from what the repository wrote (``from_mongo``): a read that
projects fields leaves the others unset, and reading one of those raises AttributeError
(as a missing key did), except the fields with defaults, which documents written before
them lack. The descriptors stay encoded as the worker stored them (``worker/jobs/
documents.py``); the worker decodes the ones it uses."""

from __future__ import annotations

from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict

from models.clock import from_ts
from models.common import Vec3
from models.world import Dims, MaskRle, SegmentPublic

#: The stored fields renamed on the model (``_id`` is ``id``).
_RENAMED = {"_id": "id"}


def unpack_mask(stored: dict[str, Any]) -> dict[str, Any]:
    """A stored mask (``service.store.segments.pack_mask``) as ``{box, counts}`` lists; a
    list of runs (documents written before packing) is taken as is."""
    counts = stored["counts"]
    if isinstance(counts, bytes | bytearray):
        counts = np.frombuffer(counts, dtype="<u4").tolist()
    return {"box": [int(x) for x in stored["box"]], "counts": [int(x) for x in counts]}


def unpack_hull(stored: Any) -> np.ndarray:
    """A stored 2-D hull (``service.store.segments.pack_hull``) as an (N, 2) float64 array;
    a list of points (documents written before packing) is taken as is."""
    if isinstance(stored, bytes | bytearray):
        return np.frombuffer(stored, dtype="<f8").reshape(-1, 2).astype(np.float64)
    return np.asarray(stored, dtype=np.float64).reshape(-1, 2)


class SegmentDoc(BaseModel):
    """One segment: where and when (frame, stamp, plane), its pixels (``pixel_box``, the
    packed ``mask``: ``rle()``), its geometry in the map frame (``centroid``, box, ``dims``
    above its plane, ``top_z``, the 2-D ``hull``, grid ``cells``), how it was seen
    (``view_depth_m``, ``pixels_per_metre``), its graph labels (0 until associated) and the
    ``position`` its sighting gives the object (``worker.association.fused_position``)."""

    model_config = ConfigDict(arbitrary_types_allowed=True)

    id: str
    map_id: str
    frame_id: str
    robot_id: str | None = None
    stamp: float
    index: int
    plane_id: int
    pixel_box: list[int]
    pixel_count: int
    mask: dict[str, Any]
    centroid: dict[str, float]
    aabb_min: dict[str, float]
    aabb_max: dict[str, float]
    dims: dict[str, float]
    top_z: float | None = None
    view_depth_m: float
    viewpoint: dict[str, float] | None = None
    voxel_count: int
    hull: np.ndarray
    cells: list[str]
    flatness: float | None = None
    top_hidden: bool = False
    crop_scale: float | None = None
    pixels_per_metre: float
    orb_count: int = 0
    instance_id: int = 0
    class_id: int = 0
    position: dict[str, float] | None = None
    #: voxels of the union ``position`` is the centre of (None: stored before it was kept)
    position_voxels: int | None = None
    #: graph_rows only: (instance, class) in each graph slot, as stored
    slots: tuple[tuple[int, int], ...] | None = None
    # the descriptors, encoded (joined in where asked for)
    voxels: bytes
    vfh: bytes
    crop: bytes
    crop_png: bytes
    orb: bytes
    orb_xy: bytes
    color_hist: list[float]
    ply: bytes

    @classmethod
    def from_mongo(cls, doc: dict[str, Any]) -> SegmentDoc:
        """The model of a stored document (graph fields already named for the slot read)."""
        fields = {_RENAMED.get(k, k): v for k, v in doc.items() if v is not None}
        if "hull" in fields:
            fields["hull"] = unpack_hull(fields["hull"])
        for name in ("instance_id", "class_id"):
            if name in fields:
                fields[name] = int(fields[name] or 0)
        return cls.model_construct(**{k: v for k, v in fields.items() if k in cls.model_fields})

    def rle(self) -> dict[str, Any]:
        """The mask as ``{box, counts}`` (``models.world.MaskRle``)."""
        return unpack_mask(self.mask)

    def sighting_position(self) -> dict[str, float]:
        """Where the segment's sighting puts its object: the fused position recorded when
        it was associated, else (segments stored before it was) the centroid."""
        return self.position or self.centroid

    def sighting(self, instance_id: int) -> dict[str, Any]:
        """The segment as a stored sighting of ``instance_id`` (an object's ``first_seen``
        and ``last_seen``, ``models.world.ObjectDoc``)."""
        return {
            "stamp": self.stamp,
            "map_id": self.map_id,
            "position": self.sighting_position(),
            "plane_id": self.plane_id,
            "frame_id": self.frame_id,
            "segment_id": self.id,
            "instance_id": instance_id,
        }

    def to_public(self, region: str | None) -> SegmentPublic:
        """The wire form; ``region``: the named region of the map holding its centroid."""
        d = self.dims
        return SegmentPublic(
            segment_id=self.id,
            frame_id=self.frame_id,
            map_id=self.map_id,
            stamp=from_ts(self.stamp),
            plane_id=self.plane_id,
            pixel_box=self.pixel_box,
            pixel_count=self.pixel_count,
            mask=MaskRle(**self.rle()),
            centroid=Vec3(**self.centroid),
            position=Vec3(**self.sighting_position()),
            aabb_min=Vec3(**self.aabb_min),
            aabb_max=Vec3(**self.aabb_max),
            dims=Dims(
                height=d["height"],
                width=d["width"],
                depth=d["depth"],
                volume=d["volume"],
                yaw_deg=d["yaw_deg"],
            ),
            view_depth_m=self.view_depth_m,
            voxel_count=self.voxel_count,
            flatness=self.flatness,
            instance_id=self.instance_id or None,
            class_id=self.class_id or None,
            region=region,
        )

    def has(self, name: str) -> bool:
        """Whether the read that made this model gave it ``name``."""
        return name in self.__dict__
