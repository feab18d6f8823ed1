"""Conversions between the perception dataclasses and the documents the store keeps."""

from __future__ import annotations

import zlib
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import cv2
import numpy as np
from bson import Binary

from models.frames import FrameDoc
from models.segments import SegmentDoc
from models.world import PlaneDoc
from service.store import Store
from service.store.segments import DESCRIPTOR_FIELDS, pack_hull, pack_mask
from worker.descriptors import decode_keys, encode_keys
from worker.pipeline import SegmentDescriptor
from worker.planes import PlaneState


def plane_from_doc(doc: PlaneDoc) -> PlaneState:
    return PlaneState(
        id=doc.id,
        height=doc.height,
        normal=np.asarray(doc.normal, dtype=np.float64),
        hull=np.asarray(doc.hull, dtype=np.float64),
        area=doc.area,
        support=doc.support,
        observations=doc.observations,
        is_floor=doc.is_floor,
        anchor=np.asarray(doc.anchor, dtype=np.float64) if doc.anchor else None,
    )


def plane_doc(p: PlaneState) -> PlaneDoc:
    return PlaneDoc(
        id=p.id,
        height=p.height,
        normal=p.normal.tolist(),
        hull=p.hull.tolist(),
        area=p.area,
        support=p.support,
        observations=p.observations,
        is_floor=p.is_floor,
        anchor=None if p.anchor is None else [float(v) for v in p.anchor],
    )


def vec(v: np.ndarray) -> dict[str, float]:
    return {"x": float(v[0]), "y": float(v[1]), "z": float(v[2])}


def encode_png(image: np.ndarray) -> bytes:
    if image.ndim == 3 and image.shape[2] == 4:
        image = cv2.cvtColor(image, cv2.COLOR_RGBA2BGRA)
    ok, buf = cv2.imencode(".png", image)
    if not ok:
        raise ValueError("PNG encoding failed")
    return buf.tobytes()


def decode_rgba(data: bytes) -> np.ndarray:
    image = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    if image is None:
        raise ValueError("stored crop is not a decodable image")
    return cv2.cvtColor(image, cv2.COLOR_BGRA2RGBA)


def encode_crop(crop: np.ndarray) -> bytes:
    """An RGBA crop for association: raw pixels behind its size, zlib level 1 (as small as
    the PNG, and decoded several times faster; candidates' crops are read all the time)."""
    h, w = crop.shape[:2]
    return np.array([h, w], "<u2").tobytes() + zlib.compress(
        np.ascontiguousarray(crop).tobytes(), 1
    )


def decode_crop(data: bytes) -> np.ndarray:
    h, w = np.frombuffer(data[:4], "<u2")
    return np.frombuffer(zlib.decompress(data[4:]), np.uint8).reshape(int(h), int(w), 4)


def ply_bytes(points: np.ndarray, colors: np.ndarray) -> bytes:
    """Binary little-endian PLY of coloured points (readable by Open3D)."""
    header = (
        "ply\nformat binary_little_endian 1.0\n"
        f"element vertex {len(points)}\n"
        "property float x\nproperty float y\nproperty float z\n"
        "property uchar red\nproperty uchar green\nproperty uchar blue\nend_header\n"
    ).encode()
    row = np.dtype(
        [("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("r", "u1"), ("g", "u1"), ("b", "u1")]
    )
    body = np.empty(len(points), dtype=row)
    body["x"], body["y"], body["z"] = points[:, 0], points[:, 1], points[:, 2]
    body["r"], body["g"], body["b"] = colors[:, 0], colors[:, 1], colors[:, 2]
    return header + body.tobytes()


def segment_id(frame_id: str, index: int) -> str:
    return f"{frame_id}:{index}"


def segment_doc(frame: FrameDoc, d: SegmentDescriptor) -> dict[str, Any]:
    """The stored form of one segment (binary descriptors as BSON binary)."""
    return {
        "_id": segment_id(frame.id, d.index),
        "map_id": frame.map_id,
        "frame_id": frame.id,
        "robot_id": frame.robot_id,
        "stamp": frame.stamp.timestamp(),
        "index": d.index,
        "plane_id": d.plane_id,
        "pixel_box": list(d.pixel_box),
        "pixel_count": d.pixel_count,
        "mask": pack_mask(d.rle),
        "centroid": vec(d.centroid),
        "aabb_min": vec(d.aabb_min),
        "aabb_max": vec(d.aabb_max),
        "dims": {
            "height": d.dims.height,
            "width": d.dims.width,
            "depth": d.dims.depth,
            "volume": d.dims.volume,
            "yaw_deg": d.dims.yaw_deg,
        },
        "top_z": d.top_z,
        "view_depth_m": d.view_depth_m,
        "viewpoint": vec(np.asarray(frame.pose.position.as_tuple())),
        "voxels": Binary(encode_keys(d.voxels)),
        "voxel_count": int(len(d.voxels)),
        "hull": pack_hull(d.hull),
        "cells": d.cells,
        "color_hist": [float(x) for x in d.color_hist],
        "vfh": Binary(d.vfh.astype("<f4").tobytes()),
        "flatness": d.flatness,
        "top_hidden": d.top_hidden,
        "crop_png": Binary(encode_png(d.crop)),
        "crop": Binary(encode_crop(d.crop)),
        "crop_scale": d.crop_scale,
        "pixels_per_metre": d.pixels_per_metre,
        "orb": Binary(d.orb_descriptors.tobytes()),
        "orb_xy": Binary(d.orb_xy.astype("<f4").tobytes()),
        "orb_count": int(len(d.orb_descriptors)),
        "ply": Binary(zlib.compress(ply_bytes(d.ply_points, d.ply_colors), 1)),
    }


@dataclass
class Candidate:
    """An earlier segment as association sees it (decoded lazily where costly)."""

    id: str
    frame_id: str
    stamp: float
    instance_id: int | None
    class_id: int | None
    hull: np.ndarray
    dims: tuple[float, float, float]
    top_z: float | None  # the top, map frame (SegmentDescriptor.top_z; None: unknown)
    view_depth_m: float
    pixels_per_metre: float
    flatness: float | None  # worker.sides.side_flatness (None: unmeasured or older)
    top_hidden: bool  # worker.segmentation.top_hidden (False for older documents)
    #: descriptor fields read with it, encoded as stored (``SegmentDoc``)
    blobs: dict[str, bytes] = field(repr=False)
    store: Store | None = field(default=None, repr=False)
    #: voxels behind its sighting's position (None: stored before it was kept)
    position_voxels: int | None = None

    def _field(self, name: str) -> bytes:
        if name not in self.blobs:  # not fetched with the candidate: load it now
            assert self.store is not None
            blob = self.store.segments.descriptor(self.id, name)
            if blob is None:
                raise KeyError(f"segment {self.id} has no {name}")
            self.blobs[name] = blob
        return bytes(self.blobs[name])

    @cached_property
    def voxels(self) -> np.ndarray:
        return decode_keys(self._field("voxels"))

    @cached_property
    def vfh(self) -> np.ndarray:
        return np.frombuffer(self._field("vfh"), dtype="<f4").astype(np.float64)

    @cached_property
    def crop(self) -> np.ndarray:
        return decode_crop(self._field("crop"))

    def load_crop(self) -> np.ndarray:
        """``crop``, as a function to hand the histogram matcher, which decodes a crop only
        where it holds no preparation of it: on the office world 13 crops a frame (0.09 ms
        each), where decoding every candidate's took about 3 ms a frame in a profile."""
        return self.crop


def _top_z(doc: SegmentDoc) -> float | None:
    """The top in the map frame; documents written before ``top_z`` have their highest
    point instead."""
    if doc.top_z is not None:
        return float(doc.top_z)
    return float(doc.aabb_max["z"]) if doc.has("aabb_max") else None


def candidate(
    doc: SegmentDoc, store: Store | None = None, blobs: dict[str, bytes] | None = None
) -> Candidate:
    """An earlier segment as a candidate; ``blobs``: descriptor fields read apart from it
    (those read with it are taken too)."""
    dims = doc.dims
    held = {f: getattr(doc, f) for f in DESCRIPTOR_FIELDS if doc.has(f)}
    return Candidate(
        id=doc.id,
        frame_id=doc.frame_id,
        stamp=float(doc.stamp),
        instance_id=doc.instance_id or None,
        class_id=doc.class_id or None,
        hull=doc.hull,
        dims=(float(dims["height"]), float(dims["width"]), float(dims["depth"])),
        top_z=_top_z(doc),
        view_depth_m=float(doc.view_depth_m),
        pixels_per_metre=float(doc.pixels_per_metre),
        flatness=None if doc.flatness is None else float(doc.flatness),
        top_hidden=bool(doc.top_hidden),
        blobs={**(blobs or {}), **held},
        store=store,
        position_voxels=doc.position_voxels,
    )


def descriptor_candidate(
    seg_id: str, frame: FrameDoc, d: SegmentDescriptor, instance_id: int, class_id: int
) -> Candidate:
    """A segment of the frame being processed, as a candidate for the next ones."""
    c = Candidate(
        id=seg_id,
        frame_id=frame.id,
        stamp=frame.stamp.timestamp(),
        instance_id=instance_id,
        class_id=class_id,
        hull=d.hull,
        dims=d.dims_tuple,
        top_z=d.top_z,
        view_depth_m=d.view_depth_m,
        pixels_per_metre=d.pixels_per_metre,
        flatness=d.flatness,
        top_hidden=d.top_hidden,
        blobs={},
    )
    c.__dict__.update(voxels=d.voxels, vfh=d.vfh, crop=d.crop)  # fill the cached properties
    return c


def sighting(
    frame: FrameDoc, d: SegmentDescriptor, seg_id: str, position: np.ndarray | None = None
) -> dict[str, Any]:
    """A sighting at ``position`` (the object's centre as far as known,
    ``worker.association.fused_position``), or at the segment's centroid."""
    return {
        "stamp": frame.stamp.timestamp(),
        "map_id": frame.map_id,
        "position": vec(d.centroid if position is None else position),
        "plane_id": d.plane_id,
        "frame_id": frame.id,
        "segment_id": seg_id,
    }
