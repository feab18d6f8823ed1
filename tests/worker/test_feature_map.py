"""The sparse feature map (Mason 2012 Sec. V): matching against a brute-force reference,
temporal stability on both sides, and the should-have-been-seen test on constructed depth."""

from __future__ import annotations

import numpy as np
import pytest

from worker.feature_map import (
    CANDIDATE,
    GONE,
    HIDDEN,
    STABLE,
    SURFACE,
    THROUGH,
    FeatureClusters,
    FeatureMapParams,
    Features,
    hamming_min,
    should_see,
    update_map,
)
from worker.feature_map import _nothing_near as nothing_near
from worker.planes import depth_sigma_m

INTR = (500.0, 500.0, 80.0, 60.0)  # a 160 x 120 camera


def _camera_at_origin_looking_x() -> np.ndarray:
    """map <- camera optical frame: camera at the origin, optical z along map +x, z up."""
    pose = np.eye(4)
    pose[:3, :3] = np.array([[0, 0, 1], [-1, 0, 0], [0, -1, 0]], dtype=float)
    return pose


def _ids_from(start: int):
    counter = {"next": start}

    def new_ids(n: int) -> np.ndarray:
        out = np.arange(counter["next"], counter["next"] + n)
        counter["next"] += n
        return out

    return new_ids


def _features(points: np.ndarray, desc: np.ndarray) -> Features:
    return Features(points, desc, np.zeros((len(points), 2), np.float32))


POINT = np.array([[1.0, 0.0, 0.0]])
DESC = np.zeros((1, 32), np.uint8)
NOTHING = _features(np.zeros((0, 3)), np.zeros((0, 32), np.uint8))


def _stable_after_k_looks(p: FeatureMapParams, new_ids) -> FeatureClusters:
    """One cluster at POINT, observed k looks in a row (frames 0 .. k-1): in the map."""
    clusters = FeatureClusters.empty(p)
    for k in range(p.stable_k):
        sight = np.full(len(clusters), SURFACE, np.int8)
        clusters = update_map(clusters, _features(POINT, DESC), sight, k, k, new_ids, p).clusters
    assert clusters.state.tolist() == [STABLE]
    return clusters


def _looks_without_it(clusters, sight_code, frames, new_ids, p):
    """The lone cluster looked at in ``frames`` (index = stamp), not found there, its place
    seen as ``sight_code``: (clusters after, the ids reported gone)."""
    gone = []
    for k in frames:
        result = update_map(clusters, NOTHING, np.array([sight_code], np.int8), k, k, new_ids, p)
        clusters = result.clusters
        gone += result.disappeared.tolist()
    return clusters, gone


def test_hamming_min_is_the_least_distance_over_the_cluster_descriptors() -> None:
    rng = np.random.default_rng(0)
    cluster = rng.integers(0, 256, size=(5, 4, 32), dtype=np.uint8)
    n_desc = np.array([1, 2, 3, 4, 4], dtype=np.int16)
    feats = rng.integers(0, 256, size=(5, 32), dtype=np.uint8)
    got = hamming_min(cluster, n_desc, feats)
    for i in range(5):
        want = min(
            int(np.unpackbits(np.bitwise_xor(cluster[i, j], feats[i])).sum())
            for j in range(n_desc[i])
        )
        assert got[i] == want


def test_matching_agrees_with_a_brute_force_reference() -> None:
    rng = np.random.default_rng(3)
    p = FeatureMapParams(stable_k=3)
    clusters = FeatureClusters.empty(p)
    start = _features(rng.uniform(0, 0.5, size=(40, 3)), rng.integers(0, 256, (40, 32), np.uint8))
    clusters = update_map(clusters, start, np.zeros(0, np.int8), 0, 0.0, _ids_from(1), p).clusters
    # a second frame: some features near old clusters with close descriptors, some not
    pts = clusters.points[:25] + rng.normal(0, 0.03, size=(25, 3))
    desc = clusters.descriptors[:25, 0].copy()
    flip = rng.random((25, 32 * 8)) < rng.uniform(0.2, 0.8, size=(25, 1))  # 20-80 % bits
    desc ^= np.packbits(flip, axis=1)
    frame = _features(pts, desc)
    sight = np.full(len(clusters), SURFACE, np.int8)
    result = update_map(clusters, frame, sight, 1, 1.0, _ids_from(1000), p)
    want = set()
    for i in range(len(clusters)):
        for j in range(len(pts)):
            if np.linalg.norm(clusters.points[i] - pts[j]) <= p.spatial_m:
                d = min(
                    int(np.unpackbits(np.bitwise_xor(clusters.descriptors[i, k], desc[j])).sum())
                    for k in range(clusters.n_descriptors[i])
                )
                if d <= p.descriptor_max:
                    want.add(int(clusters.ids[i]))
    assert set(result.matched.tolist()) == want
    assert 0 < len(want) < 25  # the test is not trivial


def test_a_feature_seen_k_looks_enters_the_map_and_goes_after_k_looks_through_it() -> None:
    p = FeatureMapParams(stable_k=3)
    point = np.array([[1.0, 0.0, 0.0]])
    desc = np.full((1, 32), 0b10101010, np.uint8)
    clusters = FeatureClusters.empty(p)
    new_ids = _ids_from(1)
    seen = _features(point, desc)
    for k in range(3):
        sight = np.full(len(clusters), SURFACE, np.int8)
        result = update_map(clusters, seen, sight, k, float(k), new_ids, p)
        clusters = result.clusters
        assert len(clusters) == 1
        assert clusters.state[0] == (STABLE if k == 2 else CANDIDATE)
    assert result.stabilised.tolist() == [1]
    assert clusters.frames[0, :3].tolist() == [2, 1, 0]
    # looks where the surface is still there but the feature not found: no evidence
    for k in range(3, 8):
        result = update_map(clusters, NOTHING, np.array([SURFACE], np.int8), k, k, new_ids, p)
        clusters = result.clusters
        assert result.disappeared.size == 0 and clusters.state[0] == STABLE
    # looks through its place: gone at the k-th, reported once
    clusters, reported = _looks_without_it(clusters, THROUGH, range(8, 13), new_ids, p)
    assert reported == [1]
    assert clusters.state[0] == GONE and clusters.state_at[0] == 10.0
    # seen again: back in the map
    result = update_map(clusters, seen, np.array([SURFACE], np.int8), 13, 13.0, new_ids, p)
    assert result.clusters.state[0] == STABLE


def test_a_miss_between_observations_resets_the_count_and_hidden_looks_do_not_count() -> None:
    p = FeatureMapParams(stable_k=3)
    new_ids = _ids_from(1)
    clusters = _stable_after_k_looks(p, new_ids)
    seen = _features(POINT, DESC)
    looks = [THROUGH, THROUGH, None, THROUGH, HIDDEN, THROUGH, THROUGH]  # None: observed
    gone_at = []
    for k, look in enumerate(looks, start=3):
        frame = seen if look is None else NOTHING
        sight = np.array([SURFACE if look is None else look], np.int8)
        result = update_map(clusters, frame, sight, k, k, new_ids, p)
        clusters = result.clusters
        if result.disappeared.size:
            gone_at.append(k)
    assert gone_at == [9]  # the third look through it in a row after the observation


def test_a_candidate_missed_once_is_forgotten() -> None:
    p = FeatureMapParams(stable_k=3)
    seen = _features(np.array([[1.0, 0.0, 0.0]]), np.zeros((1, 32), np.uint8))
    clusters = update_map(FeatureClusters.empty(p), seen, np.zeros(0, np.int8), 0, 0.0,
                          _ids_from(1), p).clusters  # fmt: skip
    result = update_map(clusters, NOTHING, np.array([THROUGH], np.int8), 1, 1.0, _ids_from(9), p)
    assert len(result.clusters) == 0 and result.dropped.tolist() == [1]


def test_new_features_of_one_frame_within_i_share_a_cluster() -> None:
    p = FeatureMapParams()
    pts = np.array([[1.0, 0, 0], [1.01, 0, 0], [1.5, 0, 0]])
    result = update_map(FeatureClusters.empty(p), _features(pts, np.zeros((3, 32), np.uint8)),
                        np.zeros(0, np.int8), 0, 0.0, _ids_from(1), p)  # fmt: skip
    assert len(result.clusters) == 2
    assert result.clusters.n_descriptors.tolist() == [2, 1]


def test_should_see_tells_surface_through_and_hidden() -> None:
    pose = _camera_at_origin_looking_x()
    depth = np.full((120, 160), 2.0, np.float32)  # a wall 2 m ahead
    depth[:, :10] = 0.0  # no reading on the left edge
    depth[100:, :] = 1.0  # something nearer low in the image
    points = np.array([
        [2.0, 0.0, 0.0],  # on the wall: the surface is there
        [1.5, 0.0, 0.0],  # in front of the wall, free space all around: seen through
        [2.6, 0.0, 0.0],  # behind the wall: hidden
        [2.0, 3.0, 0.0],  # outside the image
        [2.0, 0.3, 0.0],  # at the left edge, no reading
        [1.5, 0.0, -0.135],  # in front of the wall low down, behind the nearer thing
        [5.0, 0.0, 0.0],  # beyond the sensor's range
    ])  # fmt: skip
    got = should_see(points, pose, INTR, depth)
    assert got.tolist() == [SURFACE, THROUGH, HIDDEN, HIDDEN, HIDDEN, HIDDEN, HIDDEN]


def test_seen_through_needs_no_surface_within_the_pose_error() -> None:
    """A point 1 cm beside a pole, the pole's depth beyond it at its pixel: not seen
    through (the localization error can move the pole there)."""
    pose = _camera_at_origin_looking_x()
    depth = np.full((120, 160), 2.0, np.float32)
    depth[:, 78:83] = 1.5  # a pole 1.5 m ahead, 1.5 cm wide
    p = FeatureMapParams()
    beside = np.array([[1.5, -0.025, 0.0]])  # 2.5 cm to the right of the pole's centre
    far = np.array([[1.5, -0.1, 0.0]])
    assert should_see(beside, pose, INTR, depth, p).tolist() == [SURFACE]
    assert should_see(far, pose, INTR, depth, p).tolist() == [THROUGH]


def _nothing_near_everywhere(points, z, pose, depth, p) -> list[bool]:
    """The cylinder test against every pixel of the image (no window): the reference."""
    fx, fy, cx, cy = INTR
    vv, uu = np.nonzero(depth > 0)
    zc = depth[vv, uu].astype(np.float64)
    cam = np.stack([(uu - cx) / fx * zc, (vv - cy) / fy * zc, zc], axis=1)
    world = cam @ pose[:3, :3].T + pose[:3, 3]
    radius = np.sqrt(2.0) * (p.pose_error_m + z * np.tan(np.radians(p.pose_error_deg)))
    half = p.free_space_base_m + 3.0 * np.sqrt(2.0) * depth_sigma_m(z)
    out = []
    for i, point in enumerate(points):
        delta = world - point
        inside = (delta[:, 0] ** 2 + delta[:, 1] ** 2 < radius[i] ** 2) & (
            np.abs(delta[:, 2]) < half[i]
        )
        out.append(not inside.any())
    return out


def test_nothing_near_matches_the_whole_image_reference() -> None:
    """The windowed, batched cylinder test gives the whole-image answer on random scenes:
    boxes at random depths, holes without readings, points near and far from them."""
    rng = np.random.default_rng(7)
    pose = _camera_at_origin_looking_x()
    p = FeatureMapParams()
    answers = []
    for _ in range(20):
        depth = np.full((120, 160), rng.uniform(1.5, 3.0), np.float32)
        for _ in range(4):
            r, c = rng.integers(0, 110), rng.integers(0, 150)
            depth[r : r + rng.integers(2, 30), c : c + rng.integers(2, 30)] = rng.uniform(0.6, 3)
        depth[rng.random(depth.shape) < 0.05] = 0.0
        # points anywhere in view, and points a few cm in front of and beside a surface
        n = 20
        x = rng.uniform(0.6, 2.8, n)
        free = np.stack([x, rng.uniform(-0.15, 0.15, n) * x, rng.uniform(-0.11, 0.11, n) * x], 1)
        vv, uu = np.nonzero(depth > 0)
        pick = rng.integers(0, vv.size, n)
        d = depth[vv[pick], uu[pick]] - rng.uniform(0.0, 0.08, n)
        fx, fy, cx, cy = INTR
        cam = np.stack([(uu[pick] - cx) / fx * d, (vv[pick] - cy) / fy * d, d], axis=1)
        near = cam @ pose[:3, :3].T + pose[:3, 3] + rng.normal(0.0, 0.02, (n, 3))
        points = np.vstack([free, near])
        cam_z = points[:, 0]
        got = nothing_near(points, cam_z, pose, INTR, depth, p)
        assert got.tolist() == _nothing_near_everywhere(points, cam_z, pose, depth, p)
        answers += got.tolist()
    assert 0.2 < np.mean(answers) < 0.8  # both answers are tested, often


def test_update_map_checks_its_inputs() -> None:
    p = FeatureMapParams()
    seen = _features(np.array([[1.0, 0.0, 0.0]]), np.zeros((1, 32), np.uint8))
    with pytest.raises(ValueError, match="sight"):
        update_map(FeatureClusters.empty(p), seen, np.zeros(2, np.int8), 0, 0.0, _ids_from(1), p)


def test_the_papers_rule_counts_a_miss_where_the_surface_is_still_there() -> None:
    """``require_free_space=False``: Mason 2012's own test, any unoccluded miss counts."""
    p = FeatureMapParams(stable_k=2, require_free_space=False)
    new_ids = _ids_from(1)
    clusters = _stable_after_k_looks(p, new_ids)
    _, gone = _looks_without_it(clusters, SURFACE, range(2, 4), new_ids, p)
    assert gone == [1]
