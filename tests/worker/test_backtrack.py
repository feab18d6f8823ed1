"""The backtracking segmenter (Mason 2012 Sec. VI) on a constructed depth image: a table
plane seen from above at an angle, a box on it."""

from __future__ import annotations

import numpy as np
import pytest

from worker.backtrack import backtrack_segments, fit_planes
from worker.geometry import backproject

INTR = (300.0, 300.0, 80.0, 60.0)  # 160 x 120


def _scene(box: tuple[float, float, float] | None = (0.12, 0.10, 0.15), *, rng_seed: int = 0):
    """Depth of a horizontal table 0.8 m below a camera that looks down 45 deg, with a box
    (x size, y size, height) standing 0.8 m ahead; and the camera pose (map <- camera)."""
    c, s = np.cos(np.radians(45)), np.sin(np.radians(45))
    pose = np.eye(4)
    # optical x = map -y, optical z = forward (x) and down, optical y = down
    pose[:3, :3] = np.array([[0, -s, c], [-1, 0, 0], [0, -c, -s]], dtype=float)
    pose[:3, 3] = [0.0, 0.0, 0.8]
    h, w = 120, 160
    v, u = np.mgrid[0:h, 0:w].astype(float)
    dirs = np.stack([(u - INTR[2]) / INTR[0], (v - INTR[3]) / INTR[1], np.ones_like(u)], -1)
    world_dirs = dirs @ pose[:3, :3].T
    origin = pose[:3, 3]
    t_table = -origin[2] / world_dirs[..., 2]  # hits z = 0
    t = np.where(t_table > 0, t_table, np.inf)
    if box is not None:
        lo = np.array([0.8 - box[0] / 2, -box[1] / 2, 0.0])
        hi = np.array([0.8 + box[0] / 2, box[1] / 2, box[2]])
        with np.errstate(divide="ignore", invalid="ignore"):
            t0 = (lo - origin) / world_dirs
            t1 = (hi - origin) / world_dirs
        near = np.nanmax(np.minimum(t0, t1), axis=-1)
        far = np.nanmin(np.maximum(t0, t1), axis=-1)
        hit = (near <= far) & (near > 0)
        t = np.where(hit & (near < t), near, t)
    depth = (t * dirs[..., 2]).astype(np.float32)  # z along the optical axis
    depth[~np.isfinite(depth)] = 0.0
    rng = np.random.default_rng(rng_seed)
    depth[depth > 0] += rng.normal(0, 0.002, size=int((depth > 0).sum())).astype(np.float32)
    return depth, pose


def _map_points(depth: np.ndarray, pose: np.ndarray) -> np.ndarray:
    cam, _ = backproject(depth, *INTR)
    return cam @ pose[:3, :3].T + pose[:3, 3]


def test_fit_planes_finds_the_table() -> None:
    depth, pose = _scene(None)
    cam, _ = backproject(depth, *INTR)
    planes = fit_planes(cam, rng=0)
    assert len(planes) == 1
    normal = pose[:3, :3] @ planes[0][0]
    assert abs(abs(normal[2]) - 1.0) < 0.01  # horizontal in the map


def test_seeds_on_the_box_give_the_box() -> None:
    depth, pose = _scene()
    # three feature clusters on the box's top and front
    seeds = np.array([[0.78, 0.02, 0.15], [0.82, -0.03, 0.15], [0.74, 0.0, 0.08]])
    segments = backtrack_segments(depth, INTR, pose, seeds, np.array([7, 8, 9]), rng=0)
    assert len(segments) == 1
    seg = segments[0]
    assert seg.cluster_ids.tolist() == [7, 8, 9]
    pts = _map_points(depth, pose)
    on_box = (np.abs(pts[:, 0] - 0.8) < 0.07) & (np.abs(pts[:, 1]) < 0.06) & (pts[:, 2] > 0.012)
    cam, index = backproject(depth, *INTR)
    box_pixels = set(index[on_box].tolist())
    got = set(seg.pixels.tolist())
    assert len(got & box_pixels) >= 0.8 * len(box_pixels)
    assert len(got - box_pixels) <= 0.1 * len(got)
    assert 0.1 < seg.extent_m[2] < 0.17


def test_too_few_clusters_or_seeds_off_the_box_give_nothing() -> None:
    depth, pose = _scene()
    two = np.array([[0.78, 0.02, 0.15], [0.82, -0.03, 0.15]])
    assert backtrack_segments(depth, INTR, pose, two, np.array([1, 2]), rng=0) == []
    on_table = np.array([[0.65, 0.1, 0.0], [0.68, -0.1, 0.0], [0.7, 0.15, 0.0]])
    assert backtrack_segments(depth, INTR, pose, on_table, np.array([1, 2, 3]), rng=0) == []
    # seeds whose depth does not agree with the frame (hidden in it): no seed
    floating = np.array([[0.78, 0.02, 0.35], [0.82, -0.03, 0.35], [0.74, 0.0, 0.3]])
    assert backtrack_segments(depth, INTR, pose, floating, np.array([1, 2, 3]), rng=0) == []


def test_a_region_larger_than_the_limit_is_dropped() -> None:
    depth, pose = _scene()  # a box 12 x 10 x 15 cm
    seeds = np.array([[0.78, 0.02, 0.15], [0.82, -0.03, 0.15], [0.74, 0.0, 0.08]])
    ids = np.array([1, 2, 3])
    assert len(backtrack_segments(depth, INTR, pose, seeds, ids, rng=0)) == 1
    assert backtrack_segments(depth, INTR, pose, seeds, ids, rng=0, max_extent_m=0.1) == []


def test_inputs_are_checked() -> None:
    depth, pose = _scene()
    with pytest.raises(ValueError, match="cluster_points"):
        backtrack_segments(depth, INTR, pose, np.zeros((2, 3)), np.array([1]))
    with pytest.raises(ValueError, match="points"):
        fit_planes(np.zeros((4, 2)))


def test_backtracking_takes_cached_alignments_either_way_and_caches_what_it_makes(monkeypatch):
    """``_alignments``: a pair aligned already (by association, or an earlier backtracking)
    is taken from the ICP cache, inverted when it was made the other way; a rejected one
    is the identity; only the pair not cached is registered, and it is cached."""
    from types import SimpleNamespace

    from models.association import IcpAlignmentDoc
    from worker.jobs import backtrack as job
    from worker.registration import IcpResult

    shift = np.eye(4)
    shift[0, 3] = 0.02

    def doc(source: str, target: str, accepted: bool = True) -> IcpAlignmentDoc:
        return IcpAlignmentDoc(source=source, target=target, params="k",
                               transform=shift.reshape(-1).tolist(), fitness=0.9, rmse=0.01,
                               accepted=accepted)  # fmt: skip

    stored: list[dict] = []
    cache = SimpleNamespace(
        get_many=lambda frame, others, key: {"a": doc("f", "a"), "b": doc("b", "f"),
                                             "c": doc("f", "c", accepted=False)},  # fmt: skip
        put_many=stored.extend,
    )
    made = []

    def register(mine, target, params, centres):
        made.append(target)
        return IcpResult(np.eye(4), 0.5, 0.02, True)

    monkeypatch.setattr(job, "register", register)
    monkeypatch.setattr(job.CLOUDS, "get", lambda store, frame_id: frame_id)
    points = np.zeros((4, 3))
    out = job._alignments(SimpleNamespace(icp_cache=cache), "f", ["a", "b", "c", "d"], points,
                          ["a", "b", "c", "d"])  # fmt: skip
    assert np.allclose(out["a"].transform, shift)
    assert np.allclose(out["b"].transform, np.linalg.inv(shift))
    assert not out["c"].accepted and np.allclose(out["c"].transform, np.eye(4))
    assert made == ["d"] and [(e["source"], e["target"]) for e in stored] == [("f", "d")]


def test_regions_made_once_give_the_same_segments_as_the_depth() -> None:
    """A worker keeps a frame's regions (planes and edges masked, labelled) for the next
    backtracking: segmenting from them is the same as from the depth image."""
    from worker.backtrack import frame_regions

    depth, pose = _scene()
    seeds = np.array([[0.78, 0.02, 0.15], [0.82, -0.03, 0.15], [0.74, 0.0, 0.08]])
    ids = np.array([7, 8, 9])
    regions = frame_regions(depth, INTR, rng=0)
    assert regions.labels.shape == (depth.size,) and regions.count >= 2
    assert regions.nbytes == depth.nbytes + regions.labels.nbytes
    direct = backtrack_segments(depth, INTR, pose, seeds, ids, rng=0)
    reused = backtrack_segments(regions, INTR, pose, seeds, ids)
    assert len(direct) == len(reused) == 1
    assert np.array_equal(direct[0].pixels, reused[0].pixels)
    assert direct[0].extent_m == reused[0].extent_m
    assert direct[0].centroid == reused[0].centroid


def test_the_region_cache_drops_the_least_recently_used_beyond_its_bytes() -> None:
    from worker.backtrack import FrameRegions
    from worker.jobs.backtrack import RegionCache

    def regions() -> FrameRegions:  # 100 + 400 bytes
        return FrameRegions(np.zeros((5, 5), np.float32), np.zeros(100, np.int32), 1)

    cache = RegionCache(max_bytes=1000)
    cache.put(("f1", "d1"), regions())
    cache.put(("f2", "d2"), regions())
    assert cache.get(("f1", "d1")) is not None  # f1 now the most recently used
    cache.put(("f3", "d3"), regions())  # 1,500 bytes: f2 goes
    assert cache.get(("f2", "d2")) is None
    assert cache.get(("f1", "d1")) is not None and cache.get(("f3", "d3")) is not None
    assert cache.get(("f1", "other blob")) is None  # another image under the same id
    assert (cache.hits, cache.misses) == (3, 2)
    cache.clear()
    assert cache.get(("f1", "d1")) is None


def test_the_pipelines_supporting_planes_are_masked_as_well() -> None:
    """``support_pixels`` gives the horizontal supporting planes the pipeline finds (here
    the table), and ``frame_regions`` masks them with its RANSAC planes: a shelf board too
    small to be a RANSAC plane must not join the objects on it to the furniture."""
    from worker.backtrack import frame_regions
    from worker.pipeline import PipelineConfig, support_pixels

    depth, pose = _scene()
    depth_mm = np.round(depth * 1000).astype(np.uint16)
    support = support_pixels(depth_mm, 1000.0, INTR, pose, PipelineConfig())
    pts = _map_points(depth, pose)
    cam, index = backproject(depth, *INTR)
    table = set(index[np.abs(pts[:, 2]) < 0.01].tolist())
    got = set(support.tolist())
    assert len(got & table) >= 0.8 * len(table)
    assert len(got - table) <= 0.05 * len(got)
    regions = frame_regions(depth, INTR, rng=0, support_pixels=support)
    assert (regions.labels[support] == 0).all()  # masked, whatever RANSAC found
    seeds = np.array([[0.78, 0.02, 0.15], [0.82, -0.03, 0.15], [0.74, 0.0, 0.08]])
    assert len(backtrack_segments(regions, INTR, pose, seeds, np.array([7, 8, 9]))) == 1
