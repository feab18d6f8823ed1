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


def test_the_support_the_worker_observed_is_the_support_found_again() -> None:
    """``process_frame`` keeps the support of the planes it observed (``support_of``, with
    the frame's colour) for the backtracking: the pixels ``support_pixels`` finds again
    from the depth alone, so the cache changes no result; kept and given back exactly."""
    from worker.jobs.frame_support import SupportCache
    from worker.pipeline import (
        PipelineConfig,
        frame_geometry,
        observe_planes,
        support_key,
        support_of,
        support_pixels,
    )

    depth, pose = _scene()
    depth_mm = np.round(depth * 1000).astype(np.uint16)
    config = PipelineConfig(floor_z_m=None)  # a map's settings the planes do not read
    colour = np.random.default_rng(1).integers(0, 255, (*depth.shape, 3), dtype=np.uint8)
    geom = frame_geometry(colour, depth_mm, 1000.0, INTR, pose, config)
    observed = support_of(geom, observe_planes(geom, config))
    again = support_pixels(depth_mm, 1000.0, INTR, pose, PipelineConfig())
    assert len(again) > 1000 and np.array_equal(np.sort(observed), np.sort(again))
    assert support_key(config) == support_key(PipelineConfig())
    assert support_key(PipelineConfig(min_plane_points=500)) != support_key(config)

    cache = SupportCache(max_bytes=2 * (depth.size // 8))  # two frames' bits
    key = ("f1", "d1", support_key(config))
    cache.put(key, observed, depth.size)
    assert np.array_equal(cache.get(key), np.unique(observed))
    assert cache.get(("f1", "another blob", support_key(config))) is None
    cache.put(("f2", "d2", key[2]), observed, depth.size)
    cache.put(("f3", "d3", key[2]), observed[:10], depth.size)  # f1 goes
    assert cache.get(key) is None and cache.get(("f3", "d3", key[2])) is not None
    assert (cache.hits, cache.misses) == (2, 2)


def test_the_frames_own_segment_holding_three_seeds_is_the_object() -> None:
    """Sec. VI drops a region over the size limit (an object joined to what it touches);
    given the frame's own segments (``pipeline_segments``), the one that holds three
    seeds is the object, and one holding fewer gives nothing."""
    depth, pose = _scene()
    pts = _map_points(depth, pose)
    _, index = backproject(depth, *INTR)
    on_box = (np.abs(pts[:, 0] - 0.8) < 0.07) & (np.abs(pts[:, 1]) < 0.06) & (pts[:, 2] > 0.012)
    upper = np.sort(index[on_box & (pts[:, 2] > 0.075)])
    lower = np.sort(index[on_box & (pts[:, 2] <= 0.075)])
    seeds = np.array([[0.78, 0.02, 0.15], [0.82, -0.03, 0.15], [0.74, 0.0, 0.11]])
    ids = np.array([7, 8, 9])
    # the box is 0.15 m tall: over a limit of 0.13 m it is dropped ...
    assert backtrack_segments(depth, INTR, pose, seeds, ids, rng=0, max_extent_m=0.13) == []
    # ... and the frame's segment that holds the seeds is taken instead
    got = backtrack_segments(
        depth, INTR, pose, seeds, ids, rng=0, max_extent_m=0.13, pipeline_segments=[lower, upper]
    )
    assert len(got) == 1
    assert got[0].cluster_ids.tolist() == [7, 8, 9]
    assert set(got[0].pixels.tolist()) <= set(upper.tolist())
    assert len(got[0].pixels) >= 0.8 * len(upper)
    assert max(got[0].extent_m) <= 0.13
    # a segment holding only two of the seeds is not enough
    top_only = np.sort(index[on_box & (pts[:, 2] > 0.14)])
    assert backtrack_segments(
        depth, INTR, pose, seeds, ids, rng=0, max_extent_m=0.13, pipeline_segments=[top_only]
    ) == []


def test_seeds_on_a_masked_top_count_for_the_frames_own_segment() -> None:
    """A flat object's top is a supporting plane (masked, as the pipeline's support is):
    seeds there start no flood fill, but the frame's segment of the object that holds
    three of them is the object; seeds whose depth disagrees count for nothing."""
    from worker.backtrack import frame_regions

    depth, pose = _scene(box=(0.20, 0.16, 0.03))  # a book lying flat
    pts = _map_points(depth, pose)
    _, index = backproject(depth, *INTR)
    book = np.sort(index[(np.abs(pts[:, 0] - 0.8) < 0.11) & (np.abs(pts[:, 1]) < 0.09)
                         & (pts[:, 2] > 0.012)])  # fmt: skip
    top = index[(np.abs(pts[:, 0] - 0.8) < 0.09) & (np.abs(pts[:, 1]) < 0.07)
                & (np.abs(pts[:, 2] - 0.03) < 0.005)]  # fmt: skip
    regions = frame_regions(depth, INTR, rng=0, support_pixels=top)
    assert (regions.labels[top] == 0).all()
    seeds = np.array([[0.76, 0.03, 0.03], [0.84, -0.04, 0.03], [0.80, 0.0, 0.03]])
    ids = np.array([7, 8, 9])
    assert backtrack_segments(regions, INTR, pose, seeds, ids) == []  # no region to fill
    got = backtrack_segments(regions, INTR, pose, seeds, ids, pipeline_segments=[book])
    assert len(got) == 1 and got[0].cluster_ids.tolist() == [7, 8, 9]
    assert np.array_equal(got[0].pixels, book)
    floating = seeds + np.array([0.0, 0.0, 0.25])  # above the book: seen through, not on it
    assert backtrack_segments(regions, INTR, pose, floating, ids, pipeline_segments=[book]) == []


def test_seeds_spread_over_small_regions_of_one_segment_are_joined() -> None:
    """Regions holding fewer than three seeds each (here the box parted in two, as a depth
    edge parts a bowl's rim from its inside) give nothing by Sec. VI's rule; the
    pipeline's segment that holds all three is the object."""
    from dataclasses import replace

    from worker.backtrack import frame_regions

    depth, pose = _scene()
    pts = _map_points(depth, pose)
    _, index = backproject(depth, *INTR)
    on_box = (np.abs(pts[:, 0] - 0.8) < 0.07) & (np.abs(pts[:, 1]) < 0.06) & (pts[:, 2] > 0.012)
    regions = frame_regions(depth, INTR, rng=0)
    labels = regions.labels.copy()
    lower = index[on_box & (pts[:, 2] <= 0.075)]
    labels[lower] = regions.count  # a region of its own
    parted = replace(regions, labels=labels, count=regions.count + 1)
    seeds = np.array([[0.78, 0.02, 0.15], [0.82, -0.03, 0.15], [0.74, 0.0, 0.05]])
    ids = np.array([7, 8, 9])
    assert backtrack_segments(parted, INTR, pose, seeds, ids) == []
    box = np.sort(index[on_box])
    got = backtrack_segments(parted, INTR, pose, seeds, ids, pipeline_segments=[box])
    assert len(got) == 1 and got[0].cluster_ids.tolist() == [7, 8, 9]
    assert set(got[0].pixels.tolist()) <= set(box.tolist())
    assert len(got[0].pixels) >= 0.8 * len(box)


def test_two_backtrackings_that_cut_one_segment_make_one_event(db) -> None:
    """Two backtrackings seeded with disjoint clusters of one object take the same segment
    out of a frame: one event (its clusters joined, that frame's segment once); an event
    cut elsewhere in the frame stays its own."""
    from datetime import UTC, datetime

    from models.common import Vec3
    from models.world import FeatureEvent, FeatureSegment, MaskRle
    from service.store import Store
    from worker.jobs.backtrack import _merge, _same_object

    store = Store(db)
    def event(eid: str, clusters: list[int], cuts: list[tuple[str, tuple, int]]) -> FeatureEvent:
        segs = [
            FeatureSegment(frame_id=f, stamp=datetime(2026, 12, 25, 1, tzinfo=UTC), box=box,
                           mask=MaskRle(box=list(box), counts=[0, 4]), pixels=4,
                           centroid=Vec3(x=1.0, y=2.0, z=0.8), clusters=n, instance_id=None)
            for f, box, n in cuts
        ]  # fmt: skip
        return FeatureEvent.model_validate({
            "_id": eid, "map_id": "m", "kind": "disappeared",
            "noticed_at": datetime(2026, 12, 25, 2, tzinfo=UTC), "noticed_frame": "f9",
            "last_seen": segs[0].stamp, "position": Vec3(x=1.0, y=2.0, z=0.8),
            "clusters": clusters, "segments": segs, "instance_id": None,
        })  # fmt: skip

    store.feature_events.save(event("m:1", [1, 2, 3], [("f1", (10, 10, 50, 50), 3)]))
    store.feature_events.save(event("m:20", [20, 21, 22], [("f1", (100, 100, 140, 140), 3)]))
    new = event("m:7", [7, 8, 9, 10], [("f1", (12, 10, 52, 50), 4), ("f2", (0, 0, 9, 9), 3)])
    old = _same_object(store, "m", new)
    assert [e.id for e in old] == ["m:1"]
    merged = _merge(new, old)
    assert merged.id == "m:1" and merged.clusters == [1, 2, 3, 7, 8, 9, 10]
    assert sorted((s.frame_id, s.box) for s in merged.segments) == [
        ("f1", (12, 10, 52, 50)), ("f2", (0, 0, 9, 9))
    ]  # the f1 cut seeded by four clusters, once


def test_the_instance_a_cut_lent_is_the_object_in_a_frame_with_one_seed() -> None:
    """A frame that sees the object with one seed cuts nothing (Sec. VI: three clusters);
    where a cut elsewhere lent the object its instance, that instance's own segment in the
    frame holding the seed is taken (``min_clusters=1`` without the flood fill), and it is
    the event of the cut that lent it, not an event of its own."""
    from datetime import UTC, datetime
    from types import SimpleNamespace

    from worker.backtrack import BacktrackSegment
    from worker.jobs.backtrack import _events

    depth, pose = _scene()
    pts = _map_points(depth, pose)
    _, index = backproject(depth, *INTR)
    box = np.sort(index[(np.abs(pts[:, 0] - 0.8) < 0.07) & (np.abs(pts[:, 1]) < 0.06)
                        & (pts[:, 2] > 0.012)])  # fmt: skip
    one = np.array([[0.78, 0.02, 0.15]])
    assert backtrack_segments(depth, INTR, pose, one, np.array([7]), rng=0,
                              pipeline_segments=[box]) == []  # fmt: skip
    # one seed is enough for the segment, and the flood fill is not asked
    got = backtrack_segments(depth, INTR, pose, one, np.array([7]), rng=0,
                             pipeline_segments=[box], min_clusters=1, flood_fill=False)  # fmt: skip
    assert len(got) == 1 and np.array_equal(got[0].pixels, box)
    assert backtrack_segments(depth, INTR, pose, one, np.array([7]), rng=0, min_clusters=1,
                              flood_fill=False) == []  # fmt: skip

    def frame(fid: str) -> SimpleNamespace:
        return SimpleNamespace(id=fid, stamp=datetime(2026, 12, 25, 1, tzinfo=UTC),
                               intrinsics=SimpleNamespace(width=160))  # fmt: skip

    def seg(clusters: list[int], pixels: np.ndarray) -> BacktrackSegment:
        return BacktrackSegment(pixels, np.array(clusters), (0.1, 0.1, 0.1), (0.8, 0.0, 0.1))

    params = {"stamp": datetime(2026, 12, 25, 2, tzinfo=UTC).timestamp(), "frame_id": "f9"}
    cut = [(frame("f1"), seg([1, 2, 3], box), 5), (frame("f1"), seg([40, 41, 42], box[:9]), 6)]
    elsewhere = [(frame("f2"), seg([9], box), 5)]
    events = _events("m", params, cut, elsewhere)
    by_instance = {e.instance_id: sorted(s.frame_id for s in e.segments) for e in events}
    assert by_instance == {5: ["f1", "f2"], 6: ["f1"]}
    # the same segment as a cut of its own seeds would be an event of its own
    assert len(_events("m", params, cut + elsewhere)) == 3


def test_an_events_pieces_of_one_instance_in_a_frame_are_one_segment() -> None:
    """Two pieces of one instance cut out of one frame (the pipeline parted the object at
    a crease) are one segment: the union of their masks, its box, its pixels, the centroid
    weighted by pixels; pieces of no instance, of another, or in another frame stay."""
    from datetime import UTC, datetime

    from models.common import Vec3
    from models.world import FeatureSegment, MaskRle
    from worker.descriptors import mask_rle, rle_to_mask
    from worker.jobs.backtrack import _one_per_instance

    width = 20

    def piece(frame: str, pixels: list[int], instance: int | None, x: float) -> FeatureSegment:
        px = np.array(pixels)
        rle = mask_rle(px, width)
        return FeatureSegment(frame_id=frame, stamp=datetime(2026, 12, 25, 1, tzinfo=UTC),
                              box=tuple(rle["box"]), mask=MaskRle.model_validate(rle),
                              pixels=len(px), centroid=Vec3(x=x, y=0.0, z=0.8), clusters=3,
                              instance_id=instance)  # fmt: skip

    left = piece("f1", [41, 42, 61, 62], 5, 1.0)  # rows 2-3, columns 1-2
    right = piece("f1", [64, 65], 5, 4.0)  # row 3, columns 4-5
    segs = [left, right, piece("f1", [100], None, 0.0), piece("f1", [120], 6, 0.0),
            piece("f2", [41], 5, 0.0)]  # fmt: skip
    out = _one_per_instance(segs)
    assert len(out) == 4
    joined = [s for s in out if s.frame_id == "f1" and s.instance_id == 5]
    assert len(joined) == 1
    one = joined[0]
    assert one.box == (1, 2, 6, 4) and one.pixels == 6 and one.clusters == 6
    mask = rle_to_mask(one.mask.model_dump(), width, 10).reshape(-1)
    assert np.flatnonzero(mask).tolist() == [41, 42, 61, 62, 64, 65]
    assert one.centroid.x == pytest.approx((4 * 1.0 + 2 * 4.0) / 6)
    assert _one_per_instance([left]) == [left]
