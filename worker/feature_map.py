"""The sparse feature map of Mason, Marthi & Parr 2012 (Sec. V): ORB features of each frame
placed in 3-D, kept as *feature clusters*, and the clusters that should have been seen in a
frame but were not -- the cue that something there was an object and has gone.

Pure: arrays in, arrays out; the job (``worker/jobs/feature_map.py``) loads and stores the
clusters near the camera."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import cv2
import numpy as np
from scipy.spatial import cKDTree

from worker.planes import depth_sigma_m

CANDIDATE, STABLE, GONE = 0, 1, 2
DESCRIPTOR_BYTES = 32  # ORB
_POPCOUNT = np.array([bin(i).count("1") for i in range(256)], dtype=np.uint16)


@dataclass(frozen=True)
class FeatureMapParams:
    """Sec. V's thresholds (the paper uses the same values on every data set) and the bounds
    it suggests for a cluster's growth."""

    spatial_m: float = 0.05  # s: a feature matches a cluster this near ...
    descriptor_max: int = 150  # d: ... with an ORB Hamming distance at most this
    integrate_m: float = 0.02  # i: a feature this near joins its cluster's descriptors
    stable_k: int = 5  # k: observed k looks in a row to enter the map, missed k to be gone
    max_descriptors: int = 8  # "setting a maximum cluster size": the newest are kept
    frames_kept: int = 4  # frames remembered per cluster, for the backtracking segmenter
    candidate_ttl_s: float = 7 * 86400.0  # a candidate not looked at again is forgotten
    n_features: int = 500  # ORB features per frame
    min_range_m: float = 0.4  # a Kinect-class sensor's working range
    max_range_m: float = 3.5
    #: a cluster is hidden when the frame's depth at it is nearer than this plus 3 sigma of
    #: a depth difference (sensor noise, Nguyen 2012) -- localization error moves the
    #: projection of a point on an edge onto the surface in front of it
    occlusion_base_m: float = 0.03
    #: a miss counts only where the frame saw through the cluster's place (its depth there
    #: beyond the cluster by this plus the noise): where the surface is still there, a
    #: feature not found again is the detector's failure across a change of view, not an
    #: object gone. False: the paper's test (any unoccluded miss counts).
    require_free_space: bool = True
    free_space_base_m: float = 0.02
    #: what is left of the error between the pose that placed a cluster and this frame's.
    #: A 2-D localizer (AMCL-class) errs in x, y and yaw by a few cm and a degree or two,
    #: hardly in height; the job first aligns the two frames with ICP
    #: (``worker.jobs.feature_map``: median 7 mm, p90 3 cm left at the clusters on office),
    #: and these bound the rest. A cluster is seen through only if the frame saw no surface
    #: within what this error can move it horizontally (twice: two poses), and
    #: ``free_space_base_m`` plus the noise vertically -- else a point on a silhouette,
    #: placed from one pose and seen from another, lands beside its object, still there.
    pose_error_m: float = 0.015
    pose_error_deg: float = 0.5


@dataclass(frozen=True)
class Features:
    """ORB features of one frame with a valid depth: map-frame points, descriptors, pixels."""

    points: np.ndarray  # (N, 3) float64, map frame
    descriptors: np.ndarray  # (N, 32) uint8
    pixels: np.ndarray  # (N, 2) float32, (u, v)


@dataclass
class FeatureClusters:
    """A set of feature clusters as parallel arrays (struct of arrays, cheap to store)."""

    ids: np.ndarray  # (M,) int64
    points: np.ndarray  # (M, 3) float64
    descriptors: np.ndarray  # (M, D, 32) uint8, the newest first
    n_descriptors: np.ndarray  # (M,) int16
    seen: np.ndarray  # (M,) int16: looks in a row it was observed (capped at k)
    missed: np.ndarray  # (M,) int16: looks in a row it should have been seen and was not
    state: np.ndarray  # (M,) int8: CANDIDATE, STABLE or GONE
    frames: np.ndarray  # (M, F) int64: keys of the latest frames that observed it, -1 none
    updated: np.ndarray  # (M,) float64: stamp it was last observed
    anchor: np.ndarray  # (M,) int64: key of the frame that placed it (its points are in
    #                     that frame's coordinates: the map frame as its pose says)
    state_at: np.ndarray  # (M,) float64: stamp of its last change of state

    @staticmethod
    def empty(params: FeatureMapParams | None = None) -> FeatureClusters:
        p = params or FeatureMapParams()
        return FeatureClusters(
            ids=np.zeros(0, np.int64),
            points=np.zeros((0, 3)),
            descriptors=np.zeros((0, p.max_descriptors, DESCRIPTOR_BYTES), np.uint8),
            n_descriptors=np.zeros(0, np.int16),
            seen=np.zeros(0, np.int16),
            missed=np.zeros(0, np.int16),
            state=np.zeros(0, np.int8),
            frames=np.full((0, p.frames_kept), -1, np.int64),
            updated=np.zeros(0),
            anchor=np.zeros(0, np.int64),
            state_at=np.zeros(0),
        )

    def __len__(self) -> int:
        return int(self.ids.size)

    def take(self, keep: np.ndarray) -> FeatureClusters:
        """The clusters selected by a boolean mask or an index array."""
        return FeatureClusters(*(getattr(self, f)[keep] for f in _FIELDS))

    @staticmethod
    def concat(parts: list[FeatureClusters]) -> FeatureClusters:
        return FeatureClusters(*(np.concatenate([getattr(p, f) for p in parts]) for f in _FIELDS))


_FIELDS = ("ids", "points", "descriptors", "n_descriptors", "seen", "missed", "state",
           "frames", "updated", "anchor", "state_at")  # fmt: skip


@dataclass
class FeatureUpdate:
    """One frame's effect on the map (Sec. V's sets, by cluster id)."""

    clusters: FeatureClusters  # the clusters after the update
    expected: np.ndarray  # M2: ids that should have been observed in this frame
    matched: np.ndarray  # ids observed (M2 minus M3, and candidates seen again)
    missed: np.ndarray  # M3: ids that should have been observed and were not
    disappeared: np.ndarray  # M4: stable ids missed for the k-th look in a row (once each)
    stabilised: np.ndarray  # candidates observed for the k-th look in a row (entered the map)
    added: np.ndarray  # new candidate ids
    dropped: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    #: every id whose cluster changed (or was added or dropped): what must be stored again
    touched: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))


def detect_features(
    gray: np.ndarray,
    depth_m: np.ndarray,
    intrinsics: tuple[float, float, float, float],
    pose: np.ndarray,
    *,
    n_features: int = 500,
) -> Features:
    """ORB keypoints of the whole image placed in the map with the depth image and the pose
    (Sec. V: "We compute visual features in the current RGB frame, and project them into
    3D"). A keypoint takes the nearest valid depth in its 3x3 neighbourhood: corners sit on
    silhouettes, and the nearer surface is the one whose corner it is. Keypoints without a
    reading are dropped."""
    if gray.ndim != 2 or gray.dtype != np.uint8:
        raise ValueError("gray must be an (H, W) uint8 image")
    if depth_m.shape != gray.shape:
        raise ValueError("depth_m must have the shape of gray")
    orb = cv2.ORB_create(nfeatures=n_features)  # type: ignore[attr-defined]
    keypoints, desc = orb.detectAndCompute(gray, None)
    if desc is None or not keypoints:
        return Features(np.zeros((0, 3)), np.zeros((0, 32), np.uint8), np.zeros((0, 2), np.float32))
    uv = np.array([k.pt for k in keypoints], dtype=np.float32)
    h, w = depth_m.shape
    d = np.where(np.isfinite(depth_m) & (depth_m > 0), depth_m, np.inf).astype(np.float32)
    nearest = cv2.erode(d, np.ones((3, 3), np.uint8))  # minimum over 3x3
    u = np.clip(np.rint(uv[:, 0]).astype(int), 0, w - 1)
    v = np.clip(np.rint(uv[:, 1]).astype(int), 0, h - 1)
    z = nearest[v, u].astype(np.float64)
    ok = np.isfinite(z)
    fx, fy, cx, cy = intrinsics
    cam = np.stack([(uv[ok, 0] - cx) / fx * z[ok], (uv[ok, 1] - cy) / fy * z[ok], z[ok]], axis=1)
    points = cam @ pose[:3, :3].T + pose[:3, 3]
    return Features(points, desc[ok].astype(np.uint8), uv[ok])


def project(
    points: np.ndarray, pose: np.ndarray, intrinsics: tuple[float, float, float, float]
) -> tuple[np.ndarray, np.ndarray]:
    """Map points -> (camera z (M,), pixel (M, 2) float) for a camera at ``pose``."""
    cam = (points - pose[:3, 3]) @ pose[:3, :3]
    fx, fy, cx, cy = intrinsics
    z = cam[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        uv = np.stack([fx * cam[:, 0] / z + cx, fy * cam[:, 1] / z + cy], axis=1)
    return z, uv


HIDDEN, SURFACE, THROUGH = 0, 1, 2


def should_see(
    points: np.ndarray,
    pose: np.ndarray,
    intrinsics: tuple[float, float, float, float],
    depth_m: np.ndarray,
    params: FeatureMapParams | None = None,
    *,
    free_space: bool | np.ndarray = True,
) -> np.ndarray:
    """Sec. V's M2 test per point, as a code: HIDDEN (outside the image or the sensor's
    range, no depth reading there, or occluded: the reading nearer than the point by more
    than the noise), SURFACE (the reading agrees with the point: a surface is still there)
    or THROUGH (the reading lies beyond the point: the frame saw through the place, which
    is what a removed object leaves). M2 is every point not HIDDEN. Without
    ``free_space`` (False, or False for a point) THROUGH is not told from SURFACE: the
    test is most of the cost, and only some points' misses matter."""
    p = params or FeatureMapParams()
    if len(points) == 0:
        return np.zeros(0, np.int8)
    h, w = depth_m.shape
    z, uv = project(points, pose, intrinsics)
    inside = (z > p.min_range_m) & (z < p.max_range_m)
    with np.errstate(invalid="ignore"):
        inside &= (uv[:, 0] >= 0) & (uv[:, 0] < w - 0.5) & (uv[:, 1] >= 0) & (uv[:, 1] < h - 0.5)
    out = np.full(len(points), HIDDEN, np.int8)
    idx = np.flatnonzero(inside)
    if idx.size == 0:
        return out
    u = np.rint(uv[idx, 0]).astype(int).clip(0, w - 1)
    v = np.rint(uv[idx, 1]).astype(int).clip(0, h - 1)
    reading = depth_m[v, u].astype(np.float64)
    valid = np.isfinite(reading) & (reading > 0)
    noise = 3.0 * np.sqrt(2.0) * depth_sigma_m(z[idx])
    seen = valid & (reading >= z[idx] - (p.occlusion_base_m + noise))
    wanted = free_space if isinstance(free_space, bool) else np.asarray(free_space)[idx]
    through = seen & (reading > z[idx] + p.free_space_base_m + noise) & wanted
    if through.any():
        through[through] = _nothing_near(points[idx[through]], z[idx[through]], pose,
                                         intrinsics, depth_m, p)  # fmt: skip
    out[idx] = np.where(through, THROUGH, np.where(seen, SURFACE, HIDDEN))
    return out


def _nothing_near(
    points: np.ndarray,
    z: np.ndarray,
    pose: np.ndarray,
    intrinsics: tuple[float, float, float, float],
    depth_m: np.ndarray,
    p: FeatureMapParams,
) -> np.ndarray:
    """Per point: no surface of this frame inside the cylinder the localization error
    spans around it (radius ``sqrt(2) (e_xy + z tan e_yaw)``, half height the vertical
    slack). Only pixels near the point's projection can hold such a surface: a window of
    the cylinder's reach, projected at the nearest depth it can have."""
    fx, fy, cx, cy = intrinsics
    h, w = depth_m.shape
    radius = np.sqrt(2.0) * (p.pose_error_m + z * np.tan(np.radians(p.pose_error_deg)))
    half_height = p.free_space_base_m + 3.0 * np.sqrt(2.0) * depth_sigma_m(z)
    reach = np.hypot(radius, half_height)
    _, uv = project(points, pose, intrinsics)
    window = np.ceil(fx * reach / np.maximum(z - reach, 0.05)).astype(int)
    rot, t = pose[:3, :3], pose[:3, 3]
    out = np.ones(len(points), bool)
    for i in range(len(points)):
        u, v, r = int(round(uv[i, 0])), int(round(uv[i, 1])), int(window[i])
        u0, u1, v0, v1 = max(u - r, 0), min(u + r + 1, w), max(v - r, 0), min(v + r + 1, h)
        d = depth_m[v0:v1, u0:u1]
        vv, uu = np.nonzero(d > 0)
        if vv.size == 0:
            continue
        zc = d[vv, uu].astype(np.float64)
        cam = np.stack([(uu + u0 - cx) / fx * zc, (vv + v0 - cy) / fy * zc, zc], axis=1)
        delta = cam @ rot.T + (t - points[i])
        inside = (delta[:, 0] ** 2 + delta[:, 1] ** 2 < radius[i] ** 2) & (
            np.abs(delta[:, 2]) < half_height[i]
        )
        out[i] = not inside.any()
    return out


def hamming_min(
    cluster_desc: np.ndarray, n_desc: np.ndarray, feature_desc: np.ndarray
) -> np.ndarray:
    """For pairs (cluster i, feature i): the least Hamming distance between the feature's
    descriptor and any of the cluster's (Sec. V: "the minimum of the descriptor distance
    between f and any of the descriptors in c")."""
    xor = np.bitwise_xor(cluster_desc, feature_desc[:, None, :])
    dist = _POPCOUNT[xor].sum(axis=2)
    unused = np.arange(cluster_desc.shape[1])[None, :] >= n_desc[:, None]
    dist[unused] = 1 << 12
    return dist.min(axis=1) if dist.shape[1] else np.full(len(dist), 1 << 12)


def match(
    clusters: FeatureClusters, features: Features, params: FeatureMapParams
) -> tuple[np.ndarray, np.ndarray]:
    """(per cluster: a feature matches it, per feature: it matches a cluster) -- Sec. V:
    within s, and a descriptor distance at most d to any of the cluster's descriptors."""
    m, n = len(clusters), len(features.points)
    matched, used = np.zeros(m, bool), np.zeros(n, bool)
    if m and n:
        near = cKDTree(features.points).query_ball_point(clusters.points, r=params.spatial_m)
        ci = np.repeat(np.arange(m), [len(x) for x in near])
        fi = np.fromiter((j for x in near for j in x), dtype=np.int64, count=ci.size)
        if ci.size:
            dist = hamming_min(clusters.descriptors[ci], clusters.n_descriptors[ci],
                               features.descriptors[fi])  # fmt: skip
            hit = dist <= params.descriptor_max
            matched[ci[hit]] = True
            used[fi[hit]] = True
    return matched, used


def update_map(
    clusters: FeatureClusters,
    features: Features,
    sight: np.ndarray,
    frame_key: int,
    stamp: float,
    new_ids: Callable[[int], np.ndarray],
    params: FeatureMapParams | None = None,
) -> FeatureUpdate:
    """Fold one frame into the clusters near it (Sec. V).

    ``sight`` is ``should_see`` of the clusters in this frame (M2: not HIDDEN). A cluster
    that a feature matches (within s and d) is observed; one in M2 that none matches is
    missed (M3) -- with ``require_free_space`` only where the frame saw through it. A
    stable cluster missed for the k-th look in a row is disappeared (M4), reported once; a
    candidate is forgotten when missed, or when k looks at it in a row found it neither
    way, and enters the map when observed k looks in a row (temporal stability, both
    sides). Each feature within i of a cluster adds its descriptor to the nearest one
    without a descriptor check; a feature that neither matched nor joined a cluster starts
    a new candidate. ``new_ids(n)`` gives n fresh ids.
    """
    p = params or FeatureMapParams()
    c = clusters.take(np.arange(len(clusters)))  # a copy, updated in place below
    m, n = len(c), len(features.points)
    if sight.shape != (m,):
        raise ValueError("sight must have one code per cluster")
    expected = sight != HIDDEN
    joined = np.zeros(m, bool)
    matched, feature_used = match(c, features, p)
    if m and n:
        # integration: each feature within i of a cluster joins the nearest one
        dist_i, nearest = cKDTree(c.points).query(
            features.points, distance_upper_bound=p.integrate_m
        )
        joins = np.isfinite(dist_i)
        _add_descriptors(c, nearest[joins], features.descriptors[joins])
        joined[nearest[joins]] = True
        feature_used |= joins
    observed = matched  # a cluster observed in this frame (whether or not it was expected)
    missed = expected & ~observed
    if p.require_free_space:
        unexplained = missed & (sight == SURFACE)
        missed &= sight == THROUGH
    else:
        unexplained = np.zeros(m, bool)
    was_candidate = c.state == CANDIDATE
    c.missed[observed] = 0
    c.missed[missed] += 1
    # a candidate's looks that found it neither way count towards forgetting it
    c.missed[was_candidate & unexplained] += 1
    c.seen[observed] = np.minimum(c.seen[observed] + 1, p.stable_k)
    c.updated[observed] = stamp
    if observed.any():
        c.frames[observed] = np.concatenate(
            [np.full((int(observed.sum()), 1), frame_key, np.int64), c.frames[observed][:, :-1]],
            axis=1,
        )
    stabilised = was_candidate & observed & (c.seen >= p.stable_k)
    c.state[stabilised] = STABLE
    returned = (c.state == GONE) & observed  # seen again: the object is back
    c.state[returned] = STABLE
    gone = (c.state == STABLE) & missed & (c.missed >= p.stable_k)
    c.state[gone] = GONE
    c.state_at[stabilised | returned | gone] = stamp
    forget = was_candidate & (
        (missed & (sight == THROUGH))
        | (c.missed >= p.stable_k)
        | (~observed & (stamp - c.updated > p.candidate_ttl_s))
    )
    dropped_ids = c.ids[forget]
    changed_ids = c.ids[observed | missed | joined | (was_candidate & unexplained) | forget]
    expected_ids, matched_ids, missed_ids = c.ids[expected], c.ids[observed], c.ids[missed]
    disappeared, stable_ids = c.ids[gone], c.ids[stabilised]
    c = c.take(~forget)
    fresh = np.flatnonzero(~feature_used)
    added = _candidates(features, fresh, frame_key, stamp, new_ids, p)
    return FeatureUpdate(
        clusters=FeatureClusters.concat([c, added]),
        expected=expected_ids,
        matched=matched_ids,
        missed=missed_ids,
        disappeared=disappeared,
        stabilised=stable_ids,
        added=added.ids,
        dropped=dropped_ids,
        touched=np.concatenate([changed_ids, added.ids]),
    )


def _add_descriptors(c: FeatureClusters, idx: np.ndarray, desc: np.ndarray) -> None:
    """Push descriptors onto their clusters' lists, newest first, keeping max_descriptors."""
    for i, d in zip(idx.tolist(), desc, strict=True):
        c.descriptors[i, 1:] = c.descriptors[i, :-1].copy()
        c.descriptors[i, 0] = d
        c.n_descriptors[i] = min(int(c.n_descriptors[i]) + 1, c.descriptors.shape[1])


def _candidates(
    features: Features,
    idx: np.ndarray,
    frame_key: int,
    stamp: float,
    new_ids: Callable[[int], np.ndarray],
    p: FeatureMapParams,
) -> FeatureClusters:
    """New candidate clusters, one per feature in ``idx``; features of this frame within i
    of one another share one (the first keeps the place)."""
    if idx.size == 0:
        return FeatureClusters.empty(p)
    pts = features.points[idx]
    groups: list[list[int]] = []
    owner = np.full(idx.size, -1)
    tree = cKDTree(pts)
    for a in range(idx.size):
        if owner[a] >= 0:
            continue
        owner[a] = len(groups)
        group = [a]
        for b in tree.query_ball_point(pts[a], r=p.integrate_m):
            if owner[b] < 0:
                owner[b] = owner[a]
                group.append(b)
        groups.append(group)
    k = len(groups)
    desc = np.zeros((k, p.max_descriptors, DESCRIPTOR_BYTES), np.uint8)
    n_desc = np.zeros(k, np.int16)
    for g, members in enumerate(groups):
        take = members[: p.max_descriptors]
        desc[g, : len(take)] = features.descriptors[idx[take]]
        n_desc[g] = len(take)
    frames = np.full((k, p.frames_kept), -1, np.int64)
    frames[:, 0] = frame_key
    return FeatureClusters(
        ids=np.asarray(new_ids(k), dtype=np.int64),
        points=pts[[g[0] for g in groups]],
        descriptors=desc,
        n_descriptors=n_desc,
        seen=np.ones(k, np.int16),
        missed=np.zeros(k, np.int16),
        state=np.full(k, STABLE if p.stable_k <= 1 else CANDIDATE, np.int8),
        frames=frames,
        updated=np.full(k, stamp),
        anchor=np.full(k, frame_key, np.int64),
        state_at=np.full(k, stamp),
    )
