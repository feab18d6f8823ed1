"""One frame through Mason 2014's perception steps (Sec. IV-VI), as pure functions: map-frame
geometry, plane observations, the global plane state update, segments and descriptors.
Association with earlier segments needs the store and lives in ``worker/jobs``."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from functools import cached_property, partial

import cv2
import numpy as np
import open3d as o3d

from worker.colour_cut import MAX_OVERLAP as COLOUR_MAX_OVERLAP
from worker.colour_cut import split_by_colour
from worker.convexity import split_concave
from worker.descriptors import (
    Dimensions,
    color_crop,
    color_histogram,
    dimensions,
    footprint_cells,
    mask_rle,
    orb_features,
    pixel_box,
    voxel_keys,
)
from worker.geometry import (
    backproject,
    column_bounds,
    depth_to_metres,
    finite3,
    transform_points,
)
from worker.normals import organized_normals
from worker.planes import (
    PlaneObservation,
    PlaneState,
    depth_sigma_m,
    detect_horizontal_planes,
    matching_planes,
    merge_observation,
    merge_planes,
    plane_z,
)
from worker.polygons import convex_hull
from worker.registration import IcpParams, downsample, near
from worker.segmentation import (
    SegmentMask,
    SegmentTrace,
    segment_frame,
    top_hidden,
    unmeasured_around,
    vertical_structures,
)
from worker.sides import side_flatness
from worker.stacking import split_stacked
from worker.tops import split_by_tops
from worker.vfh import vfh

REFERENCE_PIXELS = 640 * 480
#: ``unmeasured_around`` looks this far around a segment, in processing pixels (8 pixels of
#: a 640x480 frame)
UNMEASURED_RADIUS_PX = 4
#: A frame keeps its cloud this far beyond the ICP crop radius around its segments (the
#: segments of later frames that align with it are a little elsewhere).
CLOUD_MARGIN_M = 0.25


@dataclass(frozen=True)
class PipelineConfig:
    """Parameters of the perception steps; counts are for 640x480 and scale with the image."""

    min_depth_m: float = 0.3
    max_depth_m: float = 6.0
    max_segment_depth_m: float = 4.0  # farther points are too noisy to be segmented
    min_plane_points: int = 2000
    plane_height_tolerance_m: float = 0.03
    floor_z_m: float | None = 0.0  # REP 103 mobile bases: map z = 0 on the floor
    floor_tolerance_m: float = 0.15
    min_segment_points: int = 200
    max_extent_m: float = 0.7  # Mason 2012
    min_height_m: float = 0.02
    edge_reach_m: float = 0.1  # objects in front of a plane's hull (segment_frame)
    frame_plane_heights: bool = True  # segments measured against this frame's planes
    concave_split: bool = True  # cut pieces at concave creases (worker.convexity, LCCP)
    # ... then above the small horizontal surfaces other objects rest on (worker.stacking)
    stack_split: bool = True
    # ... then at the valleys between objects of one height side by side (worker.tops)
    top_split: bool = True
    # ... then where a vertical plane parts two palettes (worker.colour_cut)
    colour_split: bool = True
    colour_overlap: float = COLOUR_MAX_OVERLAP
    voxel_m: float = 0.01  # Mason 2014 Sec. VI-A
    cell_m: float = 0.2
    ply_voxel_m: float = 0.005
    #: geometry is computed on images at most this wide (640x480 -> 320x240); colour crops
    #: and masks are reported at the frame's own resolution
    processing_width: int = 320
    icp: IcpParams = field(default_factory=IcpParams)

    def scaled_count(self, count: int, pixels: int) -> int:
        return max(20, int(round(count * pixels / REFERENCE_PIXELS)))

    def is_floor(self, height: float) -> bool:
        return self.floor_z_m is not None and abs(height - self.floor_z_m) <= self.floor_tolerance_m


@dataclass(frozen=True)
class FrameGeometry:
    """A frame at processing resolution (every ``scale``-th pixel of the original)."""

    color: np.ndarray  # (H, W, 3) RGB, area-averaged to the processing resolution
    color_full: np.ndarray  # the frame's own colour image, for crops, histograms, ORB
    points: np.ndarray  # (H, W, 3) map frame, NaN where no reading
    depth_m: np.ndarray  # (H, W) camera z, NaN where no reading
    normals: np.ndarray  # (H, W, 3) map frame, towards the camera
    viewpoint: np.ndarray  # (3,) camera position in the map
    fx: float  # at processing resolution
    fx_full: float  # of the frame's own resolution
    scale: int = 1
    full_size: tuple[int, int] = (0, 0)  # (H, W) of the original frame

    @property
    def shape(self) -> tuple[int, int]:
        return self.depth_m.shape  # type: ignore[return-value]

    @cached_property
    def valid_points(self) -> np.ndarray:
        """(N, 3) map-frame points of the pixels with a reading, in pixel order (made once:
        the ICP cloud and the frame's summary both need them)."""
        flat = self.points.reshape(-1, 3)
        return flat[finite3(flat)]

    def full_pixels(self, pixels: np.ndarray) -> np.ndarray:
        """Flat indices in the original image of the pixels covered by processing pixels."""
        if self.scale == 1:
            return pixels
        h, w = self.shape
        full_h, full_w = self.full_size
        v, u = np.divmod(pixels, w)
        s = self.scale
        dv, du = np.divmod(np.arange(s * s), s)
        vv = (v[:, None] * s + dv[None, :]).reshape(-1)
        uu = (u[:, None] * s + du[None, :]).reshape(-1)
        keep = (vv < full_h) & (uu < full_w)
        return np.sort(vv[keep] * full_w + uu[keep])


def frame_geometry(
    color: np.ndarray,
    depth: np.ndarray,
    depth_scale: float,
    intrinsics: tuple[float, float, float, float],
    camera_to_map: np.ndarray,
    config: PipelineConfig,
) -> FrameGeometry:
    """Step 1: back-project with the intrinsics, move to the map frame with the pose.

    Frames wider than ``config.processing_width`` are subsampled by an integer factor
    (nearest pixel for depth, so no depth is invented across edges; area average for
    colour), and the intrinsics scaled to match."""
    full_h, full_w = depth.shape
    if color.shape[:2] != (full_h, full_w):
        raise ValueError("color and depth must have the same size")
    scale = max(1, full_w // config.processing_width)
    fx, fy, cx, cy = intrinsics
    fx_full, color_full = float(fx), color
    if scale > 1:
        depth = depth[::scale, ::scale]
        small = (depth.shape[1], depth.shape[0])
        color = cv2.resize(color, small, interpolation=cv2.INTER_AREA)
        fx, fy = fx / scale, fy / scale
        cx, cy = (cx + 0.5) / scale - 0.5, (cy + 0.5) / scale - 0.5
    h, w = depth.shape
    cam, index = backproject(
        depth_to_metres(depth, depth_scale),
        fx,
        fy,
        cx,
        cy,
        min_depth_m=config.min_depth_m,
        max_depth_m=config.max_depth_m,
    )
    points = np.full((h * w, 3), np.nan)
    points[index] = transform_points(camera_to_map, cam)
    depth_m = np.full(h * w, np.nan)
    depth_m[index] = cam[:, 2]
    points = points.reshape(h, w, 3)
    viewpoint = camera_to_map[:3, 3].copy()
    return FrameGeometry(
        color=color,
        color_full=color_full,
        points=points,
        depth_m=depth_m.reshape(h, w),
        normals=organized_normals(
            points, viewpoint, smoothing_px=max(3, 9 // scale) | 1, step_px=max(1, 4 // scale)
        ),
        viewpoint=viewpoint,
        fx=float(fx),
        fx_full=fx_full,
        scale=scale,
        full_size=(full_h, full_w),
    )


def _split_pieces(
    pieces: list[np.ndarray], *, geom: FrameGeometry, config: PipelineConfig,
    min_part_pixels: int,
) -> list[np.ndarray]:  # fmt: skip
    """Connected pieces cut at concave creases (``worker.convexity``), then above the small
    horizontal surfaces other objects rest on (``worker.stacking``), then at the valleys
    between objects of one height side by side (``worker.tops``), then where the two sides
    of a vertical plane differ in colour (``worker.colour_cut``)."""
    parts = split_concave(pieces, geom.points, geom.normals, geom.depth_m, geom.fx,
                          min_part_pixels=min_part_pixels)  # fmt: skip
    if config.stack_split:
        parts = split_stacked(parts, geom.points, geom.normals, geom.depth_m,
                              min_part_pixels=min_part_pixels,
                              min_layer_pixels=max(1, min_part_pixels // 4),
                              min_height_m=config.min_height_m)  # fmt: skip
    if config.top_split:
        parts = split_by_tops(parts, geom.points, geom.normals, geom.depth_m,
                              min_part_pixels=min_part_pixels,
                              min_layer_pixels=max(1, min_part_pixels // 4))  # fmt: skip
    if not config.colour_split:
        return parts
    return split_by_colour(parts, geom.points, geom.color, min_part_pixels=min_part_pixels,
                           max_overlap=config.colour_overlap)  # fmt: skip


def observe_planes(geom: FrameGeometry, config: PipelineConfig) -> list[PlaneObservation]:
    """Step 2a: horizontal plane patches in this frame."""
    h, w = geom.shape
    return detect_horizontal_planes(
        geom.points,
        geom.normals,
        geom.depth_m,
        min_points=config.scaled_count(config.min_plane_points, h * w),
    )


def support_pixels(
    depth: np.ndarray,
    depth_scale: float,
    intrinsics: tuple[float, float, float, float],
    camera_to_map: np.ndarray,
    config: PipelineConfig,
) -> np.ndarray:
    """Flat pixel indices (of the frame's own resolution) of the horizontal supporting
    planes in a frame (steps 1 and 2a), for the backtracking segmenter (Mason 2012 Sec. VI)
    to mask with its RANSAC planes. The planes need no colour: the frame is given a blank
    one."""
    blank = np.zeros((*depth.shape, 3), np.uint8)
    geom = frame_geometry(blank, depth, depth_scale, intrinsics, camera_to_map, config)
    return support_of(geom, observe_planes(geom, config))


def support_of(geom: FrameGeometry, observations: list[PlaneObservation]) -> np.ndarray:
    """``support_pixels`` of a frame whose planes were observed already (the worker's own
    step 2a: the pixels do not depend on the colour)."""
    found = [geom.full_pixels(o.pixels) for o in observations]
    return np.concatenate(found) if found else np.zeros(0, np.int64)


def support_key(config: PipelineConfig) -> tuple[float, ...]:
    """The parameters ``support_pixels`` depends on (steps 1 and 2a): support found under
    one configuration stands for another only where these agree."""
    return (config.processing_width, config.min_depth_m, config.max_depth_m,
            config.min_plane_points)  # fmt: skip


@dataclass
class PlaneUpdate:
    planes: list[PlaneState]  # the whole plane state after the update
    changed: set[int]  # ids written (new or grown)
    merged: dict[int, int]  # id -> the id it merged into
    observed: list[int]  # plane id of each observation


def update_plane_state(
    planes: list[PlaneState],
    observations: list[PlaneObservation],
    new_id: Callable[[], int],
    config: PipelineConfig,
) -> PlaneUpdate:
    """Step 2b: merge observations into the global plane state (same height within
    tolerance and overlapping hull -> one plane whose hull grows). When an observation
    bridges several planes they become one; the oldest id survives."""
    state = {p.id: p for p in planes}
    changed: set[int] = set()
    merged: dict[int, int] = {}
    observed = []
    for obs in observations:
        matches = matching_planes(
            obs, list(state.values()), height_tolerance_m=config.plane_height_tolerance_m
        )
        if not matches:
            pid = new_id()
            hull = obs.hull
            state[pid] = PlaneState(
                pid,
                obs.height,
                obs.normal,
                hull,
                obs.area,
                obs.point_count,
                is_floor=config.is_floor(obs.height),
                anchor=obs.anchor,
            )
            changed.add(pid)
            observed.append(pid)
            continue
        keep = min(matches, key=lambda p: p.id)
        grown = merge_observation(keep, obs)
        for other in matches:
            if other.id != keep.id:
                grown = merge_planes(grown, other)
                merged[other.id] = keep.id
                del state[other.id]
                changed.discard(other.id)
        state[keep.id] = replace(grown, is_floor=config.is_floor(grown.height))
        changed.add(keep.id)
        observed.append(keep.id)
    for old, new in list(merged.items()):  # chains: a -> b -> c
        while new in merged:
            new = merged[new]
        merged[old] = new
    return PlaneUpdate(sorted(state.values(), key=lambda p: p.id), changed, merged, observed)


def planes_as_seen(
    update: PlaneUpdate, observations: Sequence[PlaneObservation], config: PipelineConfig
) -> list[PlaneState]:
    """The map's planes (``update.planes``, same order) with the height and tilt this frame
    measured for the ones it saw (its largest observation of each), hulls kept from the map.

    Segments are measured against these (step 3 and 4): a surface is seen through this
    frame's depth errors and pose, and the map's plane averages other frames' views of
    other parts of it. Departure from Mason 2014, which keeps one plane state. Kitchen
    (7-Scenes, 100 frames): the table's right end stood 1-2 cm above the map's plane
    (which is level in x there) and became three "instances"; with this, instances with
    sightings more than 10 cm apart 7 -> 5. Office world (192 frames, in-process):
    segmentation precision 0.950 -> 0.952, recall 0.948 -> 0.950."""
    if not config.frame_plane_heights:
        return list(update.planes)
    best: dict[int, PlaneObservation] = {}
    for pid, obs in zip(update.observed, observations, strict=True):
        if obs.anchor is not None and (pid not in best or obs.point_count > best[pid].point_count):
            best[pid] = obs
    return [
        replace(p, height=o.height, normal=o.normal, anchor=o.anchor)
        if (o := best.get(p.id))
        else p
        for p in update.planes
    ]


def find_segments(
    geom: FrameGeometry,
    planes: list[PlaneState],
    config: PipelineConfig,
    seen: Sequence[tuple[int, np.ndarray]] = (),
    *,
    trace: SegmentTrace | None = None,
) -> list[SegmentMask]:
    """Step 3: segments over the non-floor supporting planes; ``seen`` are (plane id,
    hull) of the planes as observed in this frame (``PlaneUpdate.observed``); ``trace``
    records every stage (``SegmentTrace``)."""
    h, w = geom.shape
    support = [p for p in planes if not p.is_floor]
    seen_hulls: list[list[np.ndarray]] = [[] for _ in support]
    index = {p.id: i for i, p in enumerate(support)}
    for pid, hull in seen:
        if pid in index:
            seen_hulls[index[pid]].append(hull)
    depth = np.where(geom.depth_m <= config.max_segment_depth_m, geom.depth_m, np.nan)
    points = np.where(np.isfinite(depth)[..., None], geom.points, np.nan)
    structures = vertical_structures(geom.points, geom.normals, min_extent_m=config.max_extent_m)
    masks = segment_frame(
        points,
        depth,
        support,
        exclude=structures,
        min_points=config.scaled_count(config.min_segment_points, h * w),
        max_extent_m=config.max_extent_m,
        min_height_m=config.min_height_m,
        viewpoint=geom.viewpoint,
        edge_reach_m=config.edge_reach_m,
        seen_hulls=seen_hulls,
        split=partial(_split_pieces, geom=geom, config=config,
                      min_part_pixels=config.scaled_count(2 * config.min_segment_points, h * w))
        if config.concave_split
        else None,
        trace=trace,
    )
    position = {p.id: i for i, p in enumerate(planes)}
    return [replace(m, plane=position[support[m.plane].id]) for m in masks]


@dataclass(frozen=True)
class SegmentDescriptor:
    """Everything step 4 computes for one segment (map frame unless noted)."""

    index: int
    plane_id: int
    pixels: np.ndarray  # at processing resolution
    pixel_box: tuple[int, int, int, int]  # at the frame's resolution, like rle and pixel_count
    rle: dict[str, object]
    pixel_count: int
    centroid: np.ndarray
    aabb_min: np.ndarray
    aabb_max: np.ndarray
    dims: Dimensions
    top_z: float  # map frame: its plane's height there + dims.height (descriptors.top_of)
    view_depth_m: float
    voxels: np.ndarray
    hull: np.ndarray
    cells: list[int]
    color_hist: np.ndarray
    vfh: np.ndarray
    flatness: float | None  # side_flatness: flat-sided (box) or round (None: no sides seen)
    top_hidden: bool  # its top is cut off by the image or hidden: its height is a lower bound
    unmeasured_around: float  # share of the pixels around it without depth (part_of)
    crop: np.ndarray  # RGBA, alpha = mask
    crop_scale: float
    pixels_per_metre: float  # of the crop, at the segment's depth (for histogram matching)
    orb_xy: np.ndarray
    orb_descriptors: np.ndarray
    ply_points: np.ndarray  # downsampled coloured points for export
    ply_colors: np.ndarray

    @property
    def dims_tuple(self) -> tuple[float, float, float]:
        return (self.dims.height, self.dims.width, self.dims.depth)


def vertical_sigma(geom: FrameGeometry, pixels: np.ndarray) -> np.ndarray:
    """Each pixel's vertical noise in the map: the sensor's axial noise at its depth
    (``depth_sigma_m``), carried along its ray (a depth error dz moves the point by
    dz / z_cam along the ray) onto the map's z axis."""
    pts = geom.points.reshape(-1, 3)[pixels]
    depth = geom.depth_m.reshape(-1)[pixels]
    along = np.abs(pts[:, 2] - geom.viewpoint[2]) / np.maximum(depth, 1e-6)
    return depth_sigma_m(depth) * along


def describe_segment(
    geom: FrameGeometry, mask: SegmentMask, plane: PlaneState, index: int, config: PipelineConfig
) -> SegmentDescriptor:
    """Step 4: descriptors of one segment."""
    h, w = geom.shape
    flat_points = geom.points.reshape(-1, 3)
    pts = flat_points[mask.pixels]
    normals = geom.normals.reshape(-1, 3)[mask.pixels]
    rgb = geom.color.reshape(-1, 3)[mask.pixels]
    voxels = voxel_keys(pts, config.voxel_m)
    hull = convex_hull(pts[:, :2])
    base = float(plane_z(plane, pts[:, :2].mean(axis=0))[0])  # the plane's height here
    full = geom.full_pixels(mask.pixels)
    full_w = geom.full_size[1] or w
    box = pixel_box(full, full_w)
    # its box and mask are of its outline; its colour, crop and features of its own pixels
    outline = full if mask.outline is None else geom.full_pixels(mask.outline)
    crop, crop_scale = color_crop(geom.color_full, full, box)
    view_depth = float(np.nanmean(geom.depth_m.reshape(-1)[mask.pixels]))
    orb_xy, orb_desc = orb_features(geom.color_full, full, box)
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts))
    cloud.colors = o3d.utility.Vector3dVector(rgb.astype(np.float64) / 255.0)
    sample = cloud.voxel_down_sample(config.ply_voxel_m)
    aabb_min, aabb_max = column_bounds(pts)
    dims = dimensions(
        pts, base, len(voxels), config.voxel_m, sigma_z=vertical_sigma(geom, mask.pixels)
    )
    return SegmentDescriptor(
        index=index,
        plane_id=plane.id,
        pixels=mask.pixels,
        pixel_box=box if mask.outline is None else pixel_box(outline, full_w),
        rle=mask_rle(outline, full_w),
        pixel_count=int(len(outline)),
        centroid=pts.mean(axis=0),
        aabb_min=aabb_min,
        aabb_max=aabb_max,
        dims=dims,
        top_z=base + dims.height,
        view_depth_m=view_depth,
        voxels=voxels,
        hull=hull,
        cells=footprint_cells(hull, config.cell_m),
        color_hist=color_histogram(geom.color_full.reshape(-1, 3)[full]),
        vfh=vfh(pts, normals, geom.viewpoint),
        flatness=side_flatness(pts, normals, base),
        top_hidden=top_hidden(mask.pixels, geom.depth_m),
        unmeasured_around=unmeasured_around(
            mask.pixels, geom.depth_m, radius_px=UNMEASURED_RADIUS_PX
        ),
        crop=crop,
        crop_scale=crop_scale,
        pixels_per_metre=geom.fx_full * crop_scale / max(view_depth, 1e-3),
        orb_xy=orb_xy,
        orb_descriptors=orb_desc,
        ply_points=np.asarray(sample.points, dtype=np.float32),
        ply_colors=np.clip(np.asarray(sample.colors) * 255, 0, 255).astype(np.uint8),
    )


def icp_cloud(geom: FrameGeometry, config: PipelineConfig, centres: np.ndarray) -> np.ndarray:
    """The frame's downsampled map-frame cloud kept for later ICP against other frames:
    only the region later frames can align in (around this frame's segments; a frame
    without segments is never a candidate's frame, so it keeps nothing)."""
    if len(centres) == 0:
        return np.zeros((0, 3), np.float32)
    cloud = downsample(geom.valid_points, config.icp.voxel_m)
    return cloud[near(cloud, centres, config.icp.crop_radius_m + CLOUD_MARGIN_M)]
