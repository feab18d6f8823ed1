"""Association tests between two segments (Mason 2014 Sec. VI).

Instance level (VI-A): 1 cm voxel overlap after ICP correction, |S n T| > 0.1 |S| and
>= 0.1 |T|, or one set a subset of the other. Class level (VI-B): sliding-window colour
histogram distance (total variation) with the z_s / z_t scale correction <= H, the ratio of
each of height, width and depth >= V, VFH chi-square <= F; pairs whose viewing depths differ
by more than 1 m are skipped.

Our deviations, each measured where it is defined: a 1-voxel tolerance in the overlap, an
appearance gate and a height test on instance edges, and a tighter height test (1 cm) on
class pairs.
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass

import cv2
import numpy as np

from worker.descriptors import (
    HIST_BINS,
    VOXEL_BITS,
    moved_centres,
    point_keys,
    voxel_centres,
    voxel_ijk,
)
from worker.geometry import column_bounds, transform_points
from worker.polygons import convex_hull, hull_area, inside_convex
from worker.vfh import chi_square

OVERLAP_FRACTION = 0.1
#: Deviation from the paper, measured on the simulator: with 3 cm / 1.5 deg localization
#: error and Kinect noise, two views of the same object still disagree by about a voxel
#: after ICP; counting a voxel as shared when the other set has one within 1 voxel raised
#: the pass rate of same-instance pairs (see docs/benchmarks.md).
DEFAULT_TOLERANCE_VOXELS = 1
#: Deviation from the paper: an instance edge also needs the two segments to look alike
#: (sliding-window histogram distance at most this). With the voxel tolerance, two different
#: objects a few centimetres apart can overlap after an imperfect ICP; one such edge merges
#: two instances and with them two classes. Measured on the office world (session 0): of
#: the pairs passing the voxel test, same-instance pairs have a median distance of 0.07 and
#: 90% are below 0.32; the false ones were 0.47-0.55. H is 0.21.
INSTANCE_MAX_HISTOGRAM = 0.4
#: ... relaxed to this when the overlap is strong (both shared fractions at least
#: STRONG_OVERLAP): two views of one object in one place overlap far more than neighbours
#: do, but another object put where the first stood overlaps strongly too and looks
#: different (distances near 1). Was 0.6; on the office world (192 frames) the only
#: strong pairs of different objects passing were a paper cup and a white bowl at 0.465
#: and 0.475 (after an ICP correction that left 17 cm of error), which merged the two
#: classes (classwise precision 0.753); at 0.45 they fail, 58 of the 2,523 right edges
#: fail with them and intra-instance recall goes 0.916 -> 0.908 (offline, stored edges).
INSTANCE_MAX_HISTOGRAM_STRONG = 0.45
STRONG_OVERLAP = 0.3
#: Deviation from the paper: a pair that fails the instance appearance gate is compared once
#: more with the first crop's brightness scaled to the second's (``exposure_gain``, at most
#: this factor either way), so that the camera's auto exposure does not split an object.
#: Kitchen sequence (100 frames): a white mug seen again after the camera turned away came
#: back 30% darker (mean 237 -> 180 of 255); with 4 bins a channel its 25 pairs with the
#: earlier views had distances of 0.61-0.86 and it became a second instance; with its
#: brightness matched (gains 1.28-1.36) they were 0.006-0.16.
MAX_EXPOSURE_GAIN = 1.5
#: Deviation from the paper: a segment that would start an instance of its own but lies
#: inside the footprint of the views of one nearby instance (at least INSIDE_FRACTION of its
#: voxels inside the convex hull of their hulls), lower than its top by INSIDE_BELOW_TOP_M
#: and covering at most INSIDE_MAX_AREA of that footprint, is a part of that instance
#: whatever it looks like (``part_of``): the inside of a vessel, or the one patch of an
#: object the sensor measured. Kitchen sequence (100 frames): in frames 75-79 the striped
#: mug's white wall gave no depth, only the tea inside did (1-4 cm above the table, 14-25
#: voxels, wholly inside the footprint of the mug's last three views); against most views
#: it shared too few voxels for the overlap test, the appearance gate rejected the rest
#: (histogram distances 0.73-0.78, brown against white), and it made two instances.
#: Only a segment with no depth around it counts (PART_MIN_UNMEASURED of the pixels within
#: 8 px at 640x480, ``worker.segmentation.unmeasured_around``): the rest of the object is
#: there but unmeasured. The tea had 0.75-0.89 (other kitchen segments 0.29-0.47); on the
#: office world (192 frames, one worker) without it 12 segments joined an instance this
#: way, 10 of them wrongly (objects put where larger ones stood, pieces of shelves), at
#: 0.00-0.21 (classwise precision 1.000 -> 0.987, instances P 0.948 -> 0.929).
INSIDE_FRACTION = 0.9
PART_MIN_UNMEASURED = 0.6
INSIDE_BELOW_TOP_M = 0.01
INSIDE_MAX_AREA = 0.5
#: Deviation from the paper: an instance edge also needs the two segments to reach the
#: same height above their plane, within this many standard errors of the difference
#: (``worker.decisions.view_height``, ``consensus_height``). The top above the supporting
#: plane does not depend on the viewpoint, not even when the base is hidden, but another
#: object put where the first one stood is often of another height. The new view is
#: compared with the height the candidate's instance's views agree on, so that an object
#: put in a look-alike's place (generated worlds: a grey box where its 12 % shorter copy
#: stood, a brown mug where a black sphere stood) does not join its instance, which a
#: single noisy view or a ratio of 0.8 (this rule until the fourteenth stop) let through.
#: The tops may also be at the same height in the map frame, within the same errors: two
#: views of one object measured against different planes (a shelf board not yet found, so
#: the board below was taken) disagree on the height but not on the top. Office world: a
#: mug on a shelf was two instances, 0.51 m tall over the lower board in the first two
#: sessions and 0.09 m over its own board later, tops both at 1.293 m.
#: The test is skipped when the shorter segment's top is not seen (cut off by the image or
#: hidden behind something nearer, ``worker.segmentation.top_hidden``): its height is then
#: only a lower bound. Office world (192 frames, one worker): in 12 of the 20 pieces the
#: live graph split off a true instance, a pair passed the voxel and histogram tests and
#: failed only this one: views under a shelf board or at the top of the image (0.157
#: against 0.271 m, 0.478 against 0.620 m). With the skip intra-instance recall 0.952 ->
#: 0.982, inter 0.865 -> 0.881, classwise precision 1.000 either way.
HEIGHT_SIGMAS = 3.0
#: Deviation from the paper: a class pair is scored only if the two heights above the plane
#: differ by at most this (width and depth keep the ratio V). Width and depth depend on how
#: much of the object a view shows; the top above the plane does not, and is measured to a
#: few millimetres. Measured on the office world (192 frames): a cereal box (27 cm) and its
#: 10% smaller copy (25 cm, same print) passed H, V and F (dimension ratios 0.84-0.92) and
#: became one class, classwise precision 0.876; their heights differ by 1.45-1.8 cm, while
#: of the right class edges 90% differ by at most 4 mm and 98% by at most 9 mm. With this
#: test: classwise precision 0.969, intra 0.908, inter 0.831 (offline, stored edges).
CLASS_HEIGHT_TOLERANCE_M = 0.01
MAX_DEPTH_DIFFERENCE_M = 1.0
#: crops are compared at no more than this many pixels on a side
MATCH_MAX_SIDE_PX = 64
#: a window counts only if it covers this fraction of the smaller segment's mask
MIN_WINDOW_COVERAGE = 0.5
#: Scale corrections are rounded to steps of 2^(1/SCALE_STEPS_PER_OCTAVE) (9%), so that a
#: segment compared with many candidates at slightly different depths is prepared at a few
#: scales, not one per candidate (the window sweep does not notice a 4% size change).
SCALE_STEPS_PER_OCTAVE = 8


@dataclass(frozen=True)
class ClassScores:
    histogram: float
    dimension_ratio: float
    vfh: float


def dilate_keys(keys: np.ndarray, radius: int) -> np.ndarray:
    """Voxel keys grown by ``radius`` voxels in each axis (a (2r+1)^3 neighbourhood)."""
    if radius <= 0:
        return keys
    return np.unique((keys[:, None] + _offsets(radius)[None, :]).reshape(-1))


def _offsets(radius: int) -> np.ndarray:
    steps = np.arange(-radius, radius + 1, dtype=np.int64)
    di, dj, dk = (g.reshape(-1) for g in np.meshgrid(steps, steps, steps, indexing="ij"))
    return (di << (2 * VOXEL_BITS)) + (dj << VOXEL_BITS) + dk


def _within_box(keys: np.ndarray, ijk: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    return keys[((ijk >= lo) & (ijk <= hi)).all(axis=1)]


def _count_near_both(a: np.ndarray, b: np.ndarray, radius: int) -> tuple[int, int]:
    """(voxels of ``a`` with a voxel of ``b`` within ``radius`` in every axis, and the other
    way round) for sorted unique keys: each shifted copy of ``a`` is looked up in ``b`` by
    binary search, and a hit a + o = b also marks that b is near a. (The earlier dense
    occupancy grid with two 3-D dilations gave the same counts at 17% of a worker's time on
    the office world.) Only the voxels inside the other set's box grown by ``radius`` can
    count, so the search is over those alone (neighbouring objects often share none)."""
    ia, ib = voxel_ijk(a), voxel_ijk(b)
    (lo_a, hi_a), (lo_b, hi_b) = column_bounds(ia), column_bounds(ib)
    a = _within_box(a, ia, lo_b - radius, hi_b + radius)
    b = _within_box(b, ib, lo_a - radius, hi_a + radius)
    if len(a) == 0 or len(b) == 0:
        return 0, 0
    near_a = np.zeros(len(a), dtype=bool)
    near_b = np.zeros(len(b), dtype=bool)
    last = len(b) - 1
    for offset in _offsets(radius):
        shifted = a + offset
        at = np.minimum(np.searchsorted(b, shifted), last)
        hit = b[at] == shifted
        near_a |= hit
        near_b[at[hit]] = True
    return int(near_a.sum()), int(near_b.sum())


def voxel_overlap(
    s: np.ndarray, t: np.ndarray, *, fraction: float = OVERLAP_FRACTION, tolerance: int = 0
) -> tuple[bool, int, int]:
    """Mason 2014 Sec. VI-A overlap test for sorted unique voxel keys: same instance if
    |S n T| > fraction |S| and >= fraction |T|, or one set is a subset of the other.

    With ``tolerance`` > 0 a voxel of one set counts as shared when the other set has a
    voxel within that many voxels (our deviation; see DEFAULT_TOLERANCE_VOXELS). Returns
    (same?, shared voxels of S, shared voxels of T)."""
    if len(s) == 0 or len(t) == 0:
        return False, 0, 0
    if tolerance > 0:
        s_in_t, t_in_s = _count_near_both(s, t, tolerance)
    else:
        s_in_t = t_in_s = int(np.intersect1d(s, t, assume_unique=True).size)
    subset = s_in_t == len(s) or t_in_s == len(t)
    same = (s_in_t > fraction * len(s) and t_in_s >= fraction * len(t)) or subset
    return same, s_in_t, t_in_s


def fused_position(
    own: np.ndarray, matched: list[tuple[np.ndarray, np.ndarray]], voxel_m: float = 0.01
) -> np.ndarray:
    """Centre of the object a sighting shows: the centroid of the union of its own 1 cm
    voxels and those of earlier segments of the instances it joins, in the same place
    (``worker.jobs.associate``: its candidates and up to FUSION_VIEWS_PER_INSTANCE more),
    each moved into this view's map frame by the inverse of its ICP correction
    (``matched`` holds (keys, correction) pairs). Not in Mason 2014, whose sighting is
    the segment itself.

    A view's centroid is that of the surface seen: a mug's front half, or the corner of a
    magazine stack the image border leaves. Kitchen sequence (100 frames): the views of a
    mug 9 cm wide had centroids 13 cm apart, the slivers at the image border at both ends;
    the union is the object as far as it is known. Instances with sightings more than
    10 cm apart: 5 with centroids, 3 with the candidates alone (2 once the exposure gain
    joined a mug's views), 0 with the further views."""
    return voxel_centres(fused_keys(own, matched, voxel_m), voxel_m).mean(axis=0)


def fused_keys(
    own: np.ndarray, matched: list[tuple[np.ndarray, np.ndarray]], voxel_m: float = 0.01
) -> np.ndarray:
    """The union ``fused_position`` takes the centre of: voxel keys, sorted, unique."""
    if not matched:
        return np.unique(own)
    parts, moved = [own], []
    for keys, correction in matched:
        back = np.linalg.inv(correction)
        if np.allclose(back, np.eye(4)):
            parts.append(keys)
        else:  # as transform_keys, with one sort for the union rather than one a view
            moved.append(moved_centres(keys, back, voxel_m))
    if moved:
        parts.append(point_keys(np.concatenate(moved), voxel_m))
    return np.unique(np.concatenate(parts))


@dataclass(frozen=True)
class FootprintView:
    """An earlier view of an instance, for ``part_of``: its 2-D hull and top in its own
    frame's map coordinates, and the ICP correction moving this frame's points onto it."""

    hull: np.ndarray  # (K, 2)
    top_z: float
    correction: np.ndarray  # 4x4


def part_of(
    own: np.ndarray, own_top_z: float, views: dict[int, list[FootprintView]], voxel_m: float = 0.01
) -> tuple[int, float] | None:
    """(instance, fraction inside) of the one instance whose views' footprint holds the
    segment with voxel keys ``own``: at least INSIDE_FRACTION of its voxels inside the
    convex hull of the union of the views' hulls (each moved into this frame by the inverse
    of its correction), its top at least INSIDE_BELOW_TOP_M below the highest view's top and
    its own footprint at most INSIDE_MAX_AREA of that hull. None when no instance, or more
    than one, holds it. See INSIDE_FRACTION for why."""
    centres = voxel_centres(own, voxel_m)
    if len(centres) < 3:
        return None
    own_area = hull_area(convex_hull(centres[:, :2]))
    found = []
    for instance, seen in views.items():
        if not seen or own_top_z > max(v.top_z for v in seen) - INSIDE_BELOW_TOP_M:
            continue
        corners = []
        for v in seen:
            lifted = np.column_stack([v.hull, np.full(len(v.hull), v.top_z)])
            corners.append(transform_points(np.linalg.inv(v.correction), lifted)[:, :2])
        hull = convex_hull(np.concatenate(corners))
        if len(hull) < 3 or own_area > INSIDE_MAX_AREA * hull_area(hull):
            continue
        inside = float(inside_convex(centres[:, :2], hull).mean())
        if inside >= INSIDE_FRACTION:
            found.append((instance, inside))
    return found[0] if len(found) == 1 else None


def dimension_ratio(a: tuple[float, float, float], b: tuple[float, float, float]) -> float:
    """The smallest of min/max over height, width and depth."""
    ratios = [min(x, y) / max(x, y) if max(x, y) > 0 else 1.0 for x, y in zip(a, b, strict=True)]
    return float(min(ratios))


class PreparedCrop:
    """A crop at one scale: its masked histogram and, made on first use, integral images of
    the bins it uses. Only the larger crop of a pair is swept over, so only it needs the
    integrals; most crops are the smaller one of most of their pairs and never build them
    (they are also most of the memory the cache holds)."""

    def __init__(self, crop: np.ndarray, histogram: np.ndarray) -> None:
        self.crop = crop  # RGBA at this scale
        self.mask = crop[..., 3] > 127  # (H, W) bool
        self.histogram = histogram  # (64,) counts
        self.bins = np.flatnonzero(histogram > 1e-6)  # (K,) the bins with any weight
        self._integral: np.ndarray | None = None
        self.cached = False  # held by a HistogramMatcher (whose memory count includes it)

    @property
    def integral(self) -> np.ndarray:
        """(H + 1, W + 1, K) summed-area tables of the soft-binned pixels, a channel a bin."""
        if self._integral is None:
            yy, xx = np.nonzero(self.mask)
            index, weight = soft_bins(self.crop[yy, xx, :3])
            k = len(self.bins)
            slot = np.full(HIST_BINS**3, -1)
            slot[self.bins] = np.arange(k)
            h, w = self.mask.shape
            flat = (yy * w + xx)[:, None] * k + slot[index]
            used = slot[index] >= 0  # bins of (near) zero total weight are left out
            counts = np.bincount(flat[used], weight[used], minlength=h * w * k)
            layers = counts.astype(np.float32).reshape(h, w, k)
            if k == 0:
                self._integral = np.zeros((h + 1, w + 1, 0), dtype=np.float32)
            else:
                # OpenCV's summed-area table over K channels at once: 94 us against 648 us
                # for numpy's two cumulative sums, 30 bins of 64 x 60 (float32 either way)
                table = cv2.integral(layers, sdepth=cv2.CV_32F)
                self._integral = table.reshape(h + 1, w + 1, k)
        return self._integral

    @property
    def nbytes(self) -> int:
        extra = self._integral.nbytes if self._integral is not None else 0
        return int(self.crop.nbytes + self.mask.nbytes + self.histogram.nbytes + extra)


def soft_bins(rgb: np.ndarray, bins: int = HIST_BINS) -> tuple[np.ndarray, np.ndarray]:
    """Each pixel's weight in the joint RGB histogram, shared between the two nearest bins
    of every channel (linear interpolation between bin centres): 8 (bin, weight) pairs per
    pixel summing to 1. Returns (bin indices (N, 8), weights (N, 8)); pair p takes the upper
    bin in channel c where bit c of p is set.

    The eight pairs are written one at a time over whole columns: the same values (the
    same float32 products in the same order) as broadcasting (N, 2, 2, 2) arrays, at 0.4
    times its time (numpy is slow over axes of length 2)."""
    x = rgb.astype(np.float32) * bins / 256.0 - 0.5  # position in bin units, centres at k
    lo = np.floor(x)
    frac = (x - lo).T  # (channel, N)
    sides = (
        np.clip(lo, 0, bins - 1).astype(np.int64).T,
        np.clip(lo + 1, 0, bins - 1).astype(np.int64).T,
    )  # lower, upper bin per channel
    shares = (1.0 - frac, frac)
    n = len(rgb)
    index = np.empty((8, n), dtype=np.int64)
    weight = np.empty((8, n), dtype=np.float32)
    for p in range(8):
        up = (p & 1, p >> 1 & 1, p >> 2 & 1)  # upper bin in channels 0, 1, 2
        np.multiply(sides[up[0]][0], bins, out=index[p])
        index[p] += sides[up[1]][1]
        index[p] *= bins
        index[p] += sides[up[2]][2]
        np.multiply(shares[up[0]][0], shares[up[1]][1], out=weight[p])
        weight[p] *= shares[up[2]][2]
    return index.T, weight.T


def _prepare(crop: np.ndarray, scale: float, max_side: int) -> PreparedCrop:
    h, w = crop.shape[:2]
    scale = min(scale, max_side / max(h, w))
    if scale < 1.0:
        size = (max(1, round(w * scale)), max(1, round(h * scale)))
        crop = cv2.resize(crop, size, interpolation=cv2.INTER_AREA)
    yy, xx = np.nonzero(crop[..., 3] > 127)
    index, weight = soft_bins(crop[yy, xx, :3])
    histogram = np.bincount(index.ravel(), weight.ravel(), minlength=HIST_BINS**3)
    return PreparedCrop(crop, histogram.astype(np.float32))


#: An RGBA crop, or a function returning it (see ``HistogramMatcher.distance``).
CropSource = np.ndarray | Callable[[], np.ndarray]


def _pixels(crop: CropSource) -> np.ndarray:
    return crop() if callable(crop) else crop


def _box_hist(
    integral: np.ndarray, y0: np.ndarray, x0: np.ndarray, y1: np.ndarray, x1: np.ndarray
) -> np.ndarray:
    """(K, windows) histograms of the windows [y0, y1) x [x0, x1) from (H+1, W+1, K) tables."""
    return (integral[y1, x1] - integral[y0, x1] - integral[y1, x0] + integral[y0, x0]).T


class HistogramMatcher:
    """The sliding-window histogram distance with the prepared crops remembered by key (a
    segment id, whose crop never changes): a new segment is compared with many candidates
    at few scales, and a worker meets the same candidates frame after frame. With
    ``max_bytes`` the least recently used preparations are dropped beyond that size.
    Thread-safe (a worker's job slots share one); crops are prepared outside its lock."""

    def __init__(
        self,
        *,
        stride_px: int = 2,
        max_side_px: int = MATCH_MAX_SIDE_PX,
        max_bytes: int | None = None,
    ) -> None:
        self.stride_px = stride_px
        self.max_side_px = max_side_px
        self.max_bytes = max_bytes
        self._prepared: OrderedDict[tuple[str, int], PreparedCrop] = OrderedDict()
        self._bytes = 0
        self._lock = threading.Lock()

    def clear(self) -> None:
        with self._lock:
            for prepared in self._prepared.values():
                prepared.cached = False
            self._prepared.clear()
            self._bytes = 0

    def _get(self, key: str | None, crop: CropSource, scale: float) -> PreparedCrop:
        level = round(-SCALE_STEPS_PER_OCTAVE * np.log2(scale)) if scale < 1.0 else 0
        scale = 2.0 ** (-level / SCALE_STEPS_PER_OCTAVE)
        if key is None:
            return _prepare(_pixels(crop), scale, self.max_side_px)
        slot = (key, level)
        with self._lock:
            found = self._prepared.get(slot)
            if found is not None:
                self._prepared.move_to_end(slot)
                return found
        prepared = _prepare(_pixels(crop), scale, self.max_side_px)
        with self._lock:
            found = self._prepared.get(slot)  # prepared meanwhile by another thread
            if found is not None:
                return found
            self._prepared[slot] = prepared
            prepared.cached = True
            self._bytes += prepared.nbytes
            self._trim()
        return prepared

    def _trim(self) -> None:
        """Drop the least recently used beyond ``max_bytes`` (the caller holds the lock)."""
        while self.max_bytes is not None and self._bytes > self.max_bytes and self._prepared:
            _, dropped = self._prepared.popitem(last=False)
            dropped.cached = False
            self._bytes -= dropped.nbytes

    def _integral(self, prepared: PreparedCrop) -> np.ndarray:
        """``prepared.integral``, counting its memory when it is built for a cached crop."""
        with self._lock:  # built once, and counted once
            before = prepared.nbytes
            integral = prepared.integral
            if prepared.cached:
                self._bytes += prepared.nbytes - before
                self._trim()
        return integral

    def distance(
        self,
        crop_a: CropSource,
        ppm_a: float,
        crop_b: CropSource,
        ppm_b: float,
        *,
        key_a: str | None = None,
        key_b: str | None = None,
    ) -> float:
        """Sliding-window colour-histogram distance between two RGBA segment crops (each
        the pixels, or a function giving them, called only where that crop is not held
        prepared at the scale needed: a stored candidate's crop need not be decoded).

        ``ppm_*`` is each crop's pixels per metre at the segment (focal length x crop scale
        / viewing depth). The nearer, finer crop is first scaled down to the other's
        resolution (the paper's z_s / z_t correction, done by shrinking rather than
        enlarging so no pixel is invented). Then the smaller rectangle is swept across the
        larger one: at each offset the total-variation distance between the smaller
        segment's histogram and the histogram of the larger segment's pixels under the
        window is taken; the answer is the minimum (Mason 2014 Sec. VI-B, Fig. 3). A window
        must hold at least MIN_WINDOW_COVERAGE as many segment pixels as the smaller segment
        has, so a sliver of the larger cannot match."""
        a = self._get(key_a, crop_a, min(1.0, ppm_b / ppm_a))
        b = self._get(key_b, crop_b, min(1.0, ppm_a / ppm_b))
        na_total = float(a.histogram.sum())
        if na_total == 0 or b.histogram.sum() == 0:
            return 1.0
        if a.mask.size > b.mask.size:  # sweep the smaller over the larger
            a, b = b, a
            na_total = float(a.histogram.sum())
        ha, wa = a.mask.shape
        hb, wb = b.mask.shape
        pa = a.histogram / na_total
        # window positions of the smaller rectangle over the larger (clipped where wider)
        dys = np.arange(0, max(hb - ha, 0) + 1, self.stride_px)
        dxs = np.arange(0, max(wb - wa, 0) + 1, self.stride_px)
        dy, dx = (g.reshape(-1) for g in np.meshgrid(dys, dxs, indexing="ij"))
        y1, x1 = np.minimum(dy + ha, hb), np.minimum(dx + wa, wb)
        hist_b = _box_hist(self._integral(b), dy, dx, y1, x1)  # (K_b, windows)
        nb = hist_b.sum(axis=0)
        ok = nb >= MIN_WINDOW_COVERAGE * na_total
        if not ok.any():
            return 1.0
        pb = hist_b[:, ok] / nb[ok]
        # TV over all bins: b's bins from the windows, the rest of a's mass is unmatched
        shared = np.abs(pa[b.bins][:, None] - pb).sum(axis=0)
        rest = pa.sum() - pa[b.bins].sum()
        return float(0.5 * (shared + rest).min())


def exposure_gain(crop_a: np.ndarray, crop_b: np.ndarray) -> float:
    """The factor taking the mean brightness of RGBA crop ``a``'s segment pixels to that of
    ``b``'s, clipped to [1 / MAX_EXPOSURE_GAIN, MAX_EXPOSURE_GAIN] (1 if either is empty or
    black)."""
    means = []
    for crop in (crop_a, crop_b):
        inside = crop[..., 3] > 127
        means.append(float(crop[..., :3][inside].mean()) if inside.any() else 0.0)
    if min(means) <= 0:
        return 1.0
    return float(np.clip(means[1] / means[0], 1 / MAX_EXPOSURE_GAIN, MAX_EXPOSURE_GAIN))


def with_gain(crop: np.ndarray, gain: float) -> np.ndarray:
    """An RGBA crop with its colours multiplied by ``gain`` (saturating at 255)."""
    out = crop.copy()
    out[..., :3] = np.clip(crop[..., :3].astype(np.float32) * gain, 0, 255).astype(np.uint8)
    return out


def histogram_distance(crop_a: np.ndarray, ppm_a: float, crop_b: np.ndarray, ppm_b: float) -> float:
    """``HistogramMatcher.distance`` without a cache."""
    return HistogramMatcher().distance(crop_a, ppm_a, crop_b, ppm_b)


def class_scores(
    matcher: HistogramMatcher | None,
    key_a: str | None,
    key_b: str | None,
    crop_a: CropSource,
    ppm_a: float,
    dims_a: tuple[float, float, float],
    vfh_a: np.ndarray,
    crop_b: CropSource,
    ppm_b: float,
    dims_b: tuple[float, float, float],
    vfh_b: np.ndarray,
) -> ClassScores:
    return ClassScores(
        histogram=(matcher or HistogramMatcher()).distance(
            crop_a, ppm_a, crop_b, ppm_b, key_a=key_a, key_b=key_b
        ),
        dimension_ratio=dimension_ratio(dims_a, dims_b),
        vfh=chi_square(vfh_a, vfh_b),
    )
