"""Association tests of Mason 2014 Sec. VI on constructed inputs."""

from __future__ import annotations

import numpy as np
import pytest

from worker.association import (
    ClassScores,
    FootprintView,
    HistogramMatcher,
    dimension_ratio,
    exposure_gain,
    fused_position,
    histogram_distance,
    part_of,
    voxel_overlap,
    with_gain,
)
from worker.decisions import (
    MIN_NOISE_SCALE,
    ClassRules,
    InstanceRules,
    consensus_height,
    similar_height,
    view_height,
)
from worker.descriptors import (
    decode_keys,
    encode_keys,
    footprint_cells,
    transform_keys,
    voxel_centres,
    voxel_keys,
)
from worker.graph import UnionFind, survivor


def _cube(origin, size=0.1, step=0.005):
    g = np.arange(0, size, step)
    pts = np.stack(np.meshgrid(g, g, g, indexing="ij"), axis=-1).reshape(-1, 3)
    return voxel_keys(pts + np.asarray(origin))


def test_voxel_keys_round_trip_and_compress():
    pts = np.array([[1.234, -2.005, 0.759], [1.239, -2.001, 0.751], [0.0, 0.0, 0.0]])
    keys = voxel_keys(pts, 0.01)
    assert len(keys) == 2  # the first two share a 1 cm voxel
    assert np.allclose(voxel_centres(keys).min(axis=0), [0.005, -2.005, 0.005])
    assert np.array_equal(decode_keys(encode_keys(keys)), keys)
    shifted = transform_keys(
        keys, np.array([[1, 0, 0, 0.01], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]])
    )
    assert len(np.intersect1d(shifted, keys)) == 0 and len(shifted) == 2


def test_voxel_overlap_rule():
    s = _cube((0.0, 0.0, 0.0))
    assert voxel_overlap(s, s)[0]  # identical
    assert voxel_overlap(s[:20], s)[0]  # a subset
    inside = _cube((0.08, 0.0, 0.0))  # shares 2 of 10 layers: 20% of each
    assert voxel_overlap(s, inside)[0]
    edge = _cube((0.095, 0.0, 0.0))  # shares half a layer: 5% of each
    assert not voxel_overlap(s, edge)[0]
    apart = _cube((0.2, 0.0, 0.0))
    same, a, b = voxel_overlap(s, apart)
    assert not same and a == b == 0
    # 1-voxel tolerance: a cube 1 cm off still overlaps (registration error)
    off = _cube((0.0, 0.0, 0.012))
    assert voxel_overlap(s, off, tolerance=1)[0]
    assert not voxel_overlap(s, _cube((0.0, 0.0, 0.105)), tolerance=1)[0]


@pytest.mark.parametrize("tolerance", [1, 2])
def test_voxel_overlap_tolerance_counts_match_brute_force(tolerance):
    rng = np.random.default_rng(tolerance)
    a = voxel_keys(rng.normal(0, 0.04, (400, 3)) + 1.0)
    b = voxel_keys(rng.normal(0, 0.04, (300, 3)) + [1.03, 1.0, 0.98])
    ia, ib = voxel_centres(a), voxel_centres(b)
    cheb = np.abs(ia[:, None, :] - ib[None, :, :]).max(axis=2) <= tolerance * 0.01 + 1e-6
    same, a_in_b, b_in_a = voxel_overlap(a, b, tolerance=tolerance)
    assert (a_in_b, b_in_a) == (int(cheb.any(axis=1).sum()), int(cheb.any(axis=0).sum()))
    assert 0 < a_in_b < len(a)


def test_instance_height_test_uses_the_top_when_the_planes_disagree():
    r = InstanceRules()
    # before an object's views measure their own noise: sqrt(2) axial sigmas (2.7 mm at 1 m)
    assert view_height(0.30, 1.0).sigma == pytest.approx(np.sqrt(2) * 0.001884, rel=1e-3)
    assert similar_height(view_height(0.300, 1.0), view_height(0.292, 1.0), None, None, r)
    assert not similar_height(view_height(0.30, 1.0), view_height(0.12, 1.0), None, None, r)
    # views that scatter a fifth of that (the simulator's): a copy 9 mm shorter is another
    quiet = consensus_height([(0.074, 1.0), (0.0741, 1.2), (0.0739, 0.9), (0.0742, 1.1),
                              (0.0738, 1.0), (0.0740, 1.3)])  # fmt: skip
    assert quiet is not None and quiet.scale == MIN_NOISE_SCALE
    assert not similar_height(view_height(0.065, 1.0, quiet.scale), quiet, None, None, r)
    assert similar_height(view_height(0.0735, 1.0, quiet.scale), quiet, None, None, r)
    # one view measured over the board below (0.51 m), the other over its own board
    low, own = view_height(0.51, 1.0), view_height(0.09, 1.0)
    assert not similar_height(low, own, None, None, r)
    assert similar_height(low, own, 1.293, 1.290, r)
    assert not similar_height(low, own, 1.293, 1.25, r)  # 4 cm: other tops too


def _crop(color, w=40, h=30, pattern=False):
    img = np.zeros((h, w, 4), np.uint8)
    img[..., :3] = color
    if pattern:
        img[: h // 2, :, :3] = (250, 250, 250)
    img[..., 3] = 255
    return img


def test_fused_position_is_the_centre_of_the_views_it_matched():
    """The front and back walls of a 10 cm box: each alone is 5 cm off the centre in x; the
    back wall as stored by a frame whose correction moved this frame's points 3 cm in y is
    moved back before the union, so the union's centre is the box's."""
    g = np.arange(0.0, 0.1, 0.01) + 0.005
    yy, zz = (a.reshape(-1) for a in np.meshgrid(g, g, indexing="ij"))
    front = voxel_keys(np.stack([np.full_like(yy, 1.095), 2.0 + yy, zz], axis=1))
    back = voxel_keys(np.stack([np.full_like(yy, 1.005), 2.0 + yy, zz], axis=1))
    correction = np.eye(4)
    correction[1, 3] = 0.03  # this frame's map-frame points -> the other frame's
    back_there = transform_keys(back, correction)
    assert fused_position(front, []) == pytest.approx([1.095, 2.05, 0.05], abs=1e-9)
    centre = fused_position(front, [(back_there, correction)])
    assert centre == pytest.approx([1.05, 2.05, 0.05], abs=1e-9)
    # a view matched twice counts once (a union, not a weighted mean)
    twice = fused_position(front, [(back_there, correction), (back, np.eye(4))])
    assert twice == pytest.approx([1.05, 2.05, 0.05], abs=1e-9)


def _square(x0: float, y0: float, side: float) -> np.ndarray:
    return np.array([[x0, y0], [x0 + side, y0], [x0 + side, y0 + side], [x0, y0 + side]])


def test_fused_position_moves_the_views_as_transform_keys_does_one_by_one():
    rng = np.random.default_rng(7)
    own = _cube((1.0, 2.0, 0.7), size=0.08)
    views = []
    for k in range(4):
        yaw = np.radians(rng.uniform(-3, 3))
        correction = np.eye(4)
        correction[:2, :2] = [[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]]
        correction[:3, 3] = rng.uniform(-0.03, 0.03, 3)
        views.append((_cube((1.0 + 0.02 * k, 2.0, 0.7), size=0.08), correction))
    views.append((_cube((1.05, 2.02, 0.7), size=0.05), np.eye(4)))  # no correction
    union = np.unique(
        np.concatenate(
            [own]
            + [transform_keys(keys, np.linalg.inv(c)) if not np.allclose(c, np.eye(4)) else keys
               for keys, c in views]
        )
    )  # fmt: skip
    expected = voxel_centres(union).mean(axis=0)
    assert np.array_equal(fused_position(own, views), expected)


def test_part_of_takes_a_low_patch_inside_one_instances_footprint():
    """Two views of a 10 cm square object 12 cm tall, one stored by a frame whose
    correction moved this frame's points 10 cm in x: a 2 x 2 cm patch 2-5 cm high in the
    middle is inside their footprint once that view is moved back. Not when it reaches
    the top, when it covers more than INSIDE_MAX_AREA of the footprint, when two
    instances hold it, or with that view alone and its correction ignored."""
    g = np.array([0.045, 0.055])
    xx, yy, zz = (a.reshape(-1) for a in np.meshgrid(g, g, [0.025, 0.045], indexing="ij"))
    patch = voxel_keys(np.stack([1.0 + xx, 2.0 + yy, zz], axis=1))
    shift = np.eye(4)
    shift[0, 3] = 0.1
    there = FootprintView(_square(1.1, 2.0, 0.1), 0.12, shift)  # 10 cm off in its frame
    views = {7: [FootprintView(_square(1.0, 2.0, 0.1), 0.12, np.eye(4)), there]}
    assert part_of(patch, 0.05, views) == (7, 1.0)
    assert part_of(patch, 0.05, {7: [there]}) == (7, 1.0)
    assert part_of(patch, 0.115, views) is None  # within INSIDE_BELOW_TOP_M of the top
    assert part_of(patch, 0.05, {**views, 8: views[7]}) is None  # which one?
    small = {7: [FootprintView(_square(1.044, 2.044, 0.012), 0.12, np.eye(4))]}
    assert part_of(patch, 0.05, small) is None  # the patch covers 69% of it
    ignored = {7: [FootprintView(there.hull, 0.12, np.eye(4))]}
    assert part_of(patch, 0.05, ignored) is None


def test_exposure_gain_matches_mean_brightness_within_its_limit():
    crop = np.zeros((4, 4, 4), np.uint8)
    crop[..., 3] = 255
    crop[:2, :, :3] = 200
    crop[2:, :, :3] = 100  # mean 150
    crop[3, 3, 3] = 0  # a pixel outside the mask does not count
    darker = with_gain(crop, 0.8)
    assert darker[0, 0, :3].tolist() == [160, 160, 160]
    assert exposure_gain(darker, crop) == pytest.approx(1.25, abs=0.01)
    assert exposure_gain(crop, darker) == pytest.approx(0.8, abs=0.01)
    assert exposure_gain(with_gain(crop, 0.25), crop) == 1.5  # clipped at MAX_EXPOSURE_GAIN
    assert with_gain(crop, 1.5)[0, 0, :3].tolist() == [255, 255, 255]  # saturates
    empty = crop.copy()
    empty[..., 3] = 0
    assert exposure_gain(empty, crop) == 1.0


def test_histogram_distance_identical_different_and_scaled():
    red, blue = _crop((200, 30, 30)), _crop((30, 30, 200))
    assert histogram_distance(red, 500.0, red, 500.0) == pytest.approx(0.0)
    assert histogram_distance(red, 500.0, blue, 500.0) == pytest.approx(1.0)
    half = _crop((200, 30, 30), w=20, h=15)
    assert histogram_distance(red, 1000.0, half, 500.0) == pytest.approx(0.0, abs=1e-6)


def test_sliding_window_finds_a_partial_view():
    """Mason Fig. 3: a partial segment matches the part of the full one it shows."""
    full = _crop((30, 120, 30), w=60, h=40, pattern=True)  # white top half, green bottom
    part = _crop((30, 120, 30), w=60, h=20)  # only the green part
    matcher = HistogramMatcher(stride_px=1)
    assert matcher.distance(part, 500.0, full, 500.0) == pytest.approx(0.0, abs=1e-6)
    whole_histogram_tv = 0.5  # half of the full segment is white
    assert histogram_distance(part, 500.0, full, 500.0) < whole_histogram_tv


def test_dimension_ratio_and_thresholds():
    assert dimension_ratio((0.1, 0.2, 0.3), (0.1, 0.2, 0.3)) == 1.0
    assert dimension_ratio((0.1, 0.2, 0.3), (0.1, 0.1, 0.3)) == pytest.approx(0.5)
    t = ClassRules()  # Mason 2014 Willow Garage values
    assert (t.histogram, t.dimension_ratio, t.vfh) == (0.21, 0.84, 121.0)
    assert t.accepts(ClassScores(0.2, 0.9, 100.0))
    assert not t.accepts(ClassScores(0.25, 0.9, 100.0))
    assert not t.accepts(ClassScores(0.2, 0.8, 100.0))
    assert not t.accepts(ClassScores(0.2, 0.9, 130.0))


def test_footprint_cells_cover_the_hull_with_slack():
    hull = np.array([[1.01, 2.01], [1.15, 2.01], [1.15, 2.15], [1.01, 2.15]])
    cells = footprint_cells(hull, 0.2, slack_m=0.05)
    assert len(cells) == 4  # 0.96..1.2 x 1.96..2.2 spans cells 4..6 x 9..11 -> 2 x 2
    assert footprint_cells(hull, 0.2, slack_m=0.0) == [cells[-1]]


def test_union_find_keeps_the_oldest_id():
    uf = UnionFind([5, 3, 9])
    assert uf.union(9, 5) == 5
    assert uf.union(5, 3) == 3 and uf.find(9) == 3
    assert uf.components() == {3: [5, 3, 9]} or sorted(uf.components()[3]) == [3, 5, 9]
    assert survivor([7, 4, 4, 12]) == (4, [7, 12])
    with pytest.raises(ValueError):
        survivor([])


def test_the_matcher_builds_integrals_only_for_the_swept_crop_and_bounds_its_memory():
    big = _crop((30, 120, 30), w=60, h=40, pattern=True)
    small = _crop((30, 120, 30), w=20, h=15)
    uncached = histogram_distance(small, 500.0, big, 500.0)
    matcher = HistogramMatcher()
    assert matcher.distance(small, 500.0, big, 500.0, key_a="s", key_b="b") == uncached
    prepared = {key[0]: p for key, p in matcher._prepared.items()}
    assert prepared["b"]._integral is not None  # swept over: it needs its integrals
    assert prepared["s"]._integral is None  # only its histogram is used
    assert matcher._bytes == sum(p.nbytes for p in matcher._prepared.values())
    # again from the cache, same answer; a cache too small for both keeps within its bound
    assert matcher.distance(small, 500.0, big, 500.0, key_a="s", key_b="b") == uncached
    tight = HistogramMatcher(max_bytes=prepared["b"].nbytes)
    assert tight.distance(small, 500.0, big, 500.0, key_a="s", key_b="b") == uncached
    assert tight._bytes <= prepared["b"].nbytes
    assert tight._bytes == sum(p.nbytes for p in tight._prepared.values())


def test_the_matcher_decodes_a_stored_crop_only_when_it_holds_no_preparation_of_it():
    big = _crop((30, 120, 30), w=60, h=40, pattern=True)
    small = _crop((30, 120, 30), w=20, h=15)
    loads: list[int] = []

    def load_big() -> np.ndarray:
        loads.append(1)
        return big

    expected = histogram_distance(small, 500.0, big, 500.0)
    matcher = HistogramMatcher()
    assert matcher.distance(small, 500.0, load_big, 500.0, key_a="s", key_b="b") == expected
    assert len(loads) == 1  # prepared once ...
    assert matcher.distance(small, 500.0, load_big, 500.0, key_a="s", key_b="b") == expected
    assert len(loads) == 1  # ... and then held: not decoded again
    # at another scale it is prepared (and so loaded) again
    matcher.distance(small, 1000.0, load_big, 500.0, key_a="s2", key_b="b")
    assert len(loads) == 1  # the smaller one is scaled, the larger one kept at its level
    matcher.distance(small, 250.0, load_big, 500.0, key_a="s3", key_b="b")
    assert len(loads) == 2
    # without a key nothing is held: every call loads
    HistogramMatcher().distance(small, 500.0, load_big, 500.0)
    assert len(loads) == 3


def test_soft_bins_share_each_pixel_between_the_two_nearest_bins_of_each_channel():
    from worker.association import HIST_BINS, soft_bins

    rng = np.random.default_rng(12)
    rgb = np.vstack([rng.integers(0, 256, (50, 3)), [[0, 255, 128], [16, 47, 48]]]).astype(np.uint8)
    index, weight = soft_bins(rgb)
    assert index.shape == weight.shape == (52, 8) and weight.dtype == np.float32
    for n, pixel in enumerate(rgb):  # one pixel at a time, channel by channel
        pos = pixel.astype(np.float64) * HIST_BINS / 256 - 0.5
        lower = np.floor(pos)
        for p in range(8):
            upper = [(p >> c) & 1 for c in range(3)]
            bins = [int(np.clip(lower[c] + upper[c], 0, HIST_BINS - 1)) for c in range(3)]
            share = [pos[c] - lower[c] if upper[c] else 1 - (pos[c] - lower[c]) for c in range(3)]
            assert index[n, p] == (bins[0] * HIST_BINS + bins[1]) * HIST_BINS + bins[2]
            assert weight[n, p] == pytest.approx(np.prod(share), abs=1e-6)
    assert np.allclose(weight.sum(axis=1), 1.0, atol=1e-6)
    # a pixel at a bin centre in every channel has all its weight in that one bin
    centre = soft_bins(np.array([[32, 96, 160]], np.uint8))
    assert centre[1][0, 0] == 1.0 and centre[0][0, 0] == (0 * HIST_BINS + 1) * HIST_BINS + 2
    assert soft_bins(np.zeros((0, 3), np.uint8))[0].shape == (0, 8)


def test_summed_area_tables_hold_each_bins_weight_above_and_left_of_each_pixel():
    from worker.association import _prepare, soft_bins

    rng = np.random.default_rng(11)
    crop = np.zeros((7, 5, 4), np.uint8)
    crop[..., :3] = rng.integers(0, 256, (7, 5, 3))
    crop[..., 3] = np.where(rng.random((7, 5)) > 0.3, 255, 0)
    prepared = _prepare(crop, 1.0, 64)
    table = prepared.integral
    assert table.shape == (8, 6, len(prepared.bins))
    index, weight = soft_bins(crop[..., :3].reshape(-1, 3))
    inside = (crop[..., 3] > 127).reshape(-1)
    for k, b in enumerate(prepared.bins):
        per_pixel = np.where(inside, (weight * (index == b)).sum(axis=1), 0.0).reshape(7, 5)
        brute = np.zeros((8, 6))
        brute[1:, 1:] = per_pixel.cumsum(axis=0).cumsum(axis=1)
        assert np.allclose(table[..., k], brute, atol=1e-5)
    # a single-colour crop uses few bins; a table of one bin keeps its channel axis
    flat = np.zeros((4, 3, 4), np.uint8)
    flat[..., :3], flat[..., 3] = 32, 255  # the centre of bin 0 in every channel
    one = _prepare(flat, 1.0, 64)
    assert len(one.bins) == 1 and one.integral.shape == (5, 4, 1)
    assert one.integral[-1, -1, 0] == pytest.approx(12.0)


def test_descriptor_cache_reads_each_document_once_and_keeps_within_its_bound():
    from models.segments import SegmentDoc
    from worker.jobs.associate import DescriptorCache

    class Segments:
        def __init__(self) -> None:
            self.reads: list[str] = []

        def descriptors(self, ids, fields):
            self.reads += ids
            return {
                i: SegmentDoc.from_mongo({"_id": i, **{f: f"{i}-{f}".encode() for f in fields}})
                for i in ids
            }

    class Store:
        segments = Segments()

    store = Store()
    cache = DescriptorCache(max_bytes=1000)
    first = cache.fetch(store, ["a", "b"], ("voxels", "crop"))
    assert first["a"] == {"voxels": b"a-voxels", "crop": b"a-crop"}
    again = cache.fetch(store, ["a", "b"], ("crop",))
    assert again["b"]["crop"] == b"b-crop" and store.segments.reads == ["a", "b"]
    cache.fetch(store, ["a"], ("vfh",))  # a field not held yet: read again, merged
    assert store.segments.reads == ["a", "b", "a"]
    assert cache.fetch(store, ["a"], ("voxels", "vfh"))["a"]["vfh"] == b"a-vfh"
    tiny = DescriptorCache(max_bytes=10)
    assert tiny.fetch(store, ["c", "d"], ("crop",))["d"] == {"crop": b"d-crop"}
    assert tiny._bytes <= 10
