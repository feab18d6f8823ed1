"""Pairwise alignment of two frames with ICP (Besl & McKay 1992), initialised by the
localization poses (both clouds are already in the map frame), as in Mason 2014 Sec. VI-A.
Results are cached per frame pair and parameter hash by the caller (``icp_cache``).

Simplification: Mason aligns whole frames with PCL's point-to-point ICP; frames from
different sides of a room share few surfaces, and point-to-point ICP slides along the
dominant planes. We align only the region near the new frame's segments, point-to-plane
with a Tukey robust loss, a coarse stage then a fine one, the fine stage on at most about
3,000 points of the new frame. The measurements behind each choice are in
docs/benchmarks.md ("Figures moved out of the code")."""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass

import numpy as np
import open3d as o3d

_REG = o3d.pipelines.registration
#: Neighbours of a point used for its normal (enough for point-to-plane ICP on a 2 cm grid).
NORMAL_NEIGHBOURS = 15


@dataclass(frozen=True)
class IcpParams:
    #: (voxel, max correspondence distance, iterations[, Tukey k]) per stage, coarse to
    #: fine; a stage without its own k uses ``tukey_k_m``
    stages: tuple[tuple[float, ...], ...] = ((0.06, 0.25, 20, 0.10), (0.03, 0.06, 10))
    tukey_k_m: float = 0.03
    crop_radius_m: float = 0.8
    #: a correction moving the region of interest farther than this, or rotating it more,
    #: is not believed (ICP slid along a plane or locked onto the wrong surface)
    max_translation_m: float = 0.4
    max_rotation_deg: float = 10.0
    min_fitness: float = 0.2
    #: a stage stops when fitness and inlier RMSE change by less than this (relative): as
    #: accurate as 1e-6 and faster, while 5e-4 split an instance on the tiny world
    #: (docs/benchmarks.md, "Figures moved out of the code")
    relative_change: float = 1e-4
    #: each stage uses at most about this many points of the source's region, every n-th
    #: (0: all); the target keeps all its points, so the correspondences stay as dense; see
    #: the module docstring
    source_points: tuple[int, ...] = (0, 3000)
    #: clouds kept per frame for ICP are downsampled to this voxel
    voxel_m: float = 0.03
    version: int = 3

    def key(self) -> str:
        """Hash of the parameters: a change of parameters is a different cache entry."""
        text = json.dumps(asdict(self), sort_keys=True)
        return hashlib.sha1(text.encode()).hexdigest()[:16]


@dataclass(frozen=True)
class IcpResult:
    transform: np.ndarray  # 4x4: source map-frame points -> corrected, agreeing with target
    fitness: float
    rmse: float
    accepted: bool  # False: the correction was rejected and ``transform`` is the identity


def downsample(points: np.ndarray, voxel_m: float) -> np.ndarray:
    """Voxel-grid downsampling (one point per occupied voxel, the mean) of (N, 3) points."""
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(points, np.float64)))
    return np.asarray(cloud.voxel_down_sample(voxel_m).points, dtype=np.float32)


def near(points: np.ndarray, centres: np.ndarray, radius_m: float) -> np.ndarray:
    """Indices of the points within ``radius_m`` (in x-y) of any of the centres."""
    if len(centres) == 0:
        return np.arange(len(points))
    xy = np.asarray(points[:, :2], dtype=np.float32)
    c = np.asarray(centres, dtype=np.float32)[:, :2]
    # only points in the centres' box grown by the radius can be near one; then one pass per
    # centre (a frame has a few dozen at most) instead of an (N, C) distance table
    lo, hi = c.min(axis=0) - radius_m, c.max(axis=0) + radius_m
    inside = np.flatnonzero(
        (xy[:, 0] >= lo[0]) & (xy[:, 0] <= hi[0]) & (xy[:, 1] >= lo[1]) & (xy[:, 1] <= hi[1])
    )
    x, y = xy[inside, 0], xy[inside, 1]
    keep = np.zeros(len(inside), dtype=bool)
    r2 = np.float32(radius_m**2)
    for cx, cy in c:
        keep |= (x - cx) ** 2 + (y - cy) ** 2 <= r2
    return inside[keep]


class PreparedCloud:
    """A frame's cloud downsampled and with normals at every ICP stage, computed once and
    reused for every pair the frame takes part in."""

    def __init__(self, points: np.ndarray, params: IcpParams) -> None:
        self.stages: list[tuple[o3d.geometry.PointCloud, np.ndarray]] = []
        self._regions: dict[tuple[int, float, int, bytes], o3d.geometry.PointCloud] = {}
        base = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(points, np.float64)))
        for voxel, *_ in params.stages:
            cloud = base.voxel_down_sample(voxel)
            cloud.estimate_normals(
                o3d.geometry.KDTreeSearchParamHybrid(radius=3 * voxel, max_nn=NORMAL_NEIGHBOURS)
            )
            self.stages.append((cloud, np.asarray(cloud.points)))

    def around(
        self,
        stage: int,
        centres: np.ndarray | None,
        radius_m: float,
        *,
        remember: bool = True,
        max_points: int = 0,
    ) -> o3d.geometry.PointCloud:
        """This stage's cloud, only within ``radius_m`` of the centres, and every n-th point
        of that where it has more than ``max_points`` (0: all); with ``remember`` the region
        is kept (a new frame is aligned with several others around the same centres; a
        target's region, around another frame's centres, is used once)."""
        cloud, pts = self.stages[stage]
        if centres is None and max_points <= 0:
            return cloud
        where = b"" if centres is None else np.asarray(centres).round(3).tobytes()
        key = (stage, radius_m, max_points, where)
        found = self._regions.get(key)
        if found is None:
            index = np.arange(len(pts)) if centres is None else near(pts, centres, radius_m)
            stride = -(-len(index) // max_points) if max_points > 0 else 1
            found = cloud.select_by_index(index[::stride].tolist())
            if remember:
                self._regions[key] = found
        return found


def register(source: np.ndarray | PreparedCloud, target: np.ndarray | PreparedCloud,
             params: IcpParams, *, centres: np.ndarray | None = None) -> IcpResult:  # fmt: skip
    """Align ``source`` onto ``target`` (both map frame) from the identity; with ``centres``
    only the region around them (the new frame's segments) is used."""
    src_prep = source if isinstance(source, PreparedCloud) else PreparedCloud(source, params)
    tgt_prep = target if isinstance(target, PreparedCloud) else PreparedCloud(target, params)
    transform = np.eye(4)
    result = None
    for stage, (_, distance, iterations, *own_k) in enumerate(params.stages):
        loss = _REG.TukeyLoss(k=own_k[0] if own_k else params.tukey_k_m)
        most = params.source_points[stage] if stage < len(params.source_points) else 0
        src = src_prep.around(stage, centres, params.crop_radius_m, max_points=most)
        tgt = tgt_prep.around(stage, centres, params.crop_radius_m, remember=False)
        if len(src.points) < 30 or len(tgt.points) < 30:
            return IcpResult(np.eye(4), 0.0, 0.0, False)
        result = _REG.registration_icp(
            src, tgt, distance, transform,
            _REG.TransformationEstimationPointToPlane(loss),
            _REG.ICPConvergenceCriteria(max_iteration=int(iterations),
                                        relative_fitness=params.relative_change,
                                        relative_rmse=params.relative_change),
        )  # fmt: skip
        transform = np.asarray(result.transformation)
    assert result is not None
    angle = np.degrees(np.arccos(np.clip((np.trace(transform[:3, :3]) - 1) / 2, -1, 1)))
    probe = np.asarray(centres, dtype=np.float64) if centres is not None else np.zeros((1, 3))
    moved = probe @ transform[:3, :3].T + transform[:3, 3]
    shift = float(np.max(np.linalg.norm(moved - probe, axis=1))) if len(probe) else 0.0
    accepted = (
        result.fitness >= params.min_fitness
        and shift <= params.max_translation_m
        and angle <= params.max_rotation_deg
    )
    return IcpResult(
        transform if accepted else np.eye(4),
        float(result.fitness),
        float(result.inlier_rmse),
        bool(accepted),
    )
