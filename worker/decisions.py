"""The association decisions (Mason 2014 Sec. VI) as pure functions over scores and
descriptors, with their thresholds in one object (``AssociationRules``): whether two
segments are one instance, whether two are compared as a class pair, whether a class
pair passes, and which classes a new segment joins. ``worker.jobs.associate`` fetches the
candidates, runs ICP and writes the graph; ``worker.clustering.graph`` applies the same
class rule to stored edges.

Both decisions also compare heights above the plane with their errors (``view_height``,
``consensus_height``): an instance's views agree on its height, and the scatter of those
views, not a fixed tolerance, says how far another view or object may lie from it."""

from __future__ import annotations

import heapq
from collections.abc import Iterable
from dataclasses import dataclass, field

import numpy as np

from worker import association
from worker.planes import depth_sigma_m
from worker.sides import FLAT_SIDED_SPLIT, same_side_shape

#: One view's height above its plane (``worker.descriptors.top_of``) is the difference of
#: two means, the top layer's and the plane's, and each keeps about one axial standard
#: deviation of the sensor at the view's range (Nguyen et al. 2012): a structured-light
#: sensor finds disparity by correlating windows of its pattern, so neighbouring points
#: share their depth errors and averaging a layer does not remove them. Hence sqrt(2) axial sigmas,
#: at least MIN_VIEW_HEIGHT_SIGMA_M. This is the error assumed of a view before its object
#: has been seen often enough to measure its own (NOISE_SCALE_VIEWS).
MIN_VIEW_HEIGHT_SIGMA_M = 0.0015
#: With at least this many views the object's views show how far their heights scatter:
#: the model's error is scaled by their robust spread (1.4826 MAD of the residuals over
#: each one's model error), not below MIN_NOISE_SCALE. Measured: the real kitchen
#: sequence's instances scatter 0.6-2.6 times the model, the simulator's objects 0.03-0.7
#: times (median 0.1; its depth noise is independent per pixel, so a layer's mean does
#: average it away) -- a factor of ten no fixed error fits both.
NOISE_SCALE_VIEWS = 5
#: ... the simulator's views have a heavy tail (at 2.2-2.6 m the 99th percentile of a
#: view's distance from its object's height is 6.9 mm, 0.3 axial sigmas, where the MAD
#: spread says 1.6 mm): this floor, 0.2 of the model (0.28 axial sigmas), keeps such
#: views in their instance.
MIN_NOISE_SCALE = 0.2
#: The class test assumes this scale for an object seen fewer than NOISE_SCALE_VIEWS
#: times (the least the model is scaled by): a class pair in doubt fails, since classes
#: that should be one are joined by a later pair, once their views are enough to measure
#: their noise, but classes joined wrongly are never split again.
CLASS_PRIOR_SCALE = MIN_NOISE_SCALE
#: The error of a height agreed by several views is not below this (plane fits and the
#: sensor's own distortions are common to the views).
MIN_CONSENSUS_SIGMA_M = 0.001
#: Views of an instance kept for its height (``consensus_height``), newest last.
HEIGHT_VIEWS_KEPT = 16


@dataclass(frozen=True)
class Height:
    """A height above the supporting plane (m), its standard error, and the scale of the
    views' error against the model's (``consensus_height``; 1: not measured)."""

    value: float
    sigma: float
    scale: float = 1.0


def view_height_sigma_m(depth_m: float, scale: float = 1.0) -> float:
    """The error of one view's height at this range: sqrt(2) axial sigmas, times ``scale``
    (the object's views' own, ``consensus_height``), at least MIN_VIEW_HEIGHT_SIGMA_M."""
    axial = float(depth_sigma_m(np.array([depth_m]))[0])
    return max(MIN_VIEW_HEIGHT_SIGMA_M, scale * np.sqrt(2.0) * axial)


def _view_sigmas_m(depths_m: np.ndarray) -> np.ndarray:
    """``view_height_sigma_m`` (scale 1) of many views at once."""
    return np.maximum(MIN_VIEW_HEIGHT_SIGMA_M, np.sqrt(2.0) * depth_sigma_m(depths_m))


def view_height(height_m: float, depth_m: float, scale: float = 1.0) -> Height:
    """One view's height, with the error of a view at this range (``view_height_sigma_m``)."""
    return Height(height_m, view_height_sigma_m(depth_m, scale), scale)


def consensus_height(
    views: Iterable[tuple[float, float]], prior_scale: float = 1.0
) -> Height | None:
    """The height several views (height, view depth) agree on: their median, with the
    median's standard error (1.25 sigma / sqrt(n) of the views' typical sigma, at least
    MIN_CONSENSUS_SIGMA_M), the views' sigma scaled by their own scatter once there are
    NOISE_SCALE_VIEWS of them, by ``prior_scale`` before (``noise_scale``). None without
    views."""
    rows = np.array([(float(h), float(d)) for h, d in views], dtype=np.float64).reshape(-1, 2)
    if not len(rows):
        return None
    heights = rows[:, 0]
    model = _view_sigmas_m(rows[:, 1])
    value = float(np.median(heights))
    scale = prior_scale
    if len(rows) >= NOISE_SCALE_VIEWS:
        spread = 1.4826 * float(np.median(np.abs(heights - value) / model))
        scale = max(MIN_NOISE_SCALE, spread)
    typical = max(MIN_VIEW_HEIGHT_SIGMA_M, scale * float(np.median(model)))
    sigma = typical if len(rows) == 1 else 1.25 * typical / np.sqrt(len(rows))
    return Height(value, float(max(sigma, MIN_CONSENSUS_SIGMA_M)), float(scale))


def noise_scale(instances: Iterable[Iterable[tuple[float, float]]]) -> float:
    """The sensor's height noise against the model, as the objects already seen often
    (NOISE_SCALE_VIEWS views or more) show it: the median of their scales; 1 (the model)
    when none has. One sensor serves a map, so what its other objects' views scatter by is
    the best guess for an object seen only once or twice."""
    scales = []
    for views in instances:
        rows = list(views)
        if len(rows) >= NOISE_SCALE_VIEWS:
            agreed = consensus_height(rows)
            if agreed is not None:
                scales.append(agreed.scale)
    return float(np.median(scales)) if scales else 1.0


def heights_agree(a: Height, b: Height, sigmas: float) -> bool:
    """Whether two heights differ by at most ``sigmas`` standard errors of their difference."""
    return abs(a.value - b.value) <= sigmas * float(np.hypot(a.sigma, b.sigma))


@dataclass(frozen=True)
class InstanceRules:
    """Same instance (Mason 2014 Sec. VI-A) and our deviations; each default's reason is
    at its constant in ``worker.association``."""

    #: |S n T| > f |S| and >= f |T| (the paper's f)
    overlap_fraction: float = association.OVERLAP_FRACTION
    tolerance_voxels: int = association.DEFAULT_TOLERANCE_VOXELS
    max_histogram: float = association.INSTANCE_MAX_HISTOGRAM
    max_histogram_strong: float = association.INSTANCE_MAX_HISTOGRAM_STRONG
    strong_overlap: float = association.STRONG_OVERLAP
    #: heights (and tops) more than this many standard errors of their difference apart
    #: are two objects (``similar_height``)
    height_sigmas: float = association.HEIGHT_SIGMAS


@dataclass(frozen=True)
class ClassRules:
    """Same class (Mason 2014 Sec. VI-B; Sec. VII-A: H=0.21, V=0.84, F=121 on Willow
    Garage, H=0.35, V=0.71, F=291 on Mobile Objects) and our additions.

    Classes join by single linkage, as in the paper: a segment joins every class one of
    its pairs passes with, joining those classes. ``ClassRules.min_support`` switches to
    average linkage (Sokal and Michener's UPGMA; the average-linkage agglomerative
    clustering of Duda, Hart and Stork, Sec. 10.9): a segment joins a class, and two
    classes become one, only when that share of the class pairs compared between them
    pass, so that a chain A ~ B ~ C does not join A and C through one loose pair.
    Measured, it is not the default: the views of one class pass in few of their pairs,
    and average linkage split classes far more than it kept confusers apart
    (docs/benchmarks.md, tenth stop)."""

    histogram: float = 0.21
    dimension_ratio: float = 0.84
    vfh: float = 121.0
    #: not the paper's: flat-sided and round segments are not compared (worker/sides.py)
    flatness_split: float | None = FLAT_SIDED_SPLIT
    #: heights above the plane this far apart, plus their measurement noise, differ
    height_tolerance_m: float = association.CLASS_HEIGHT_TOLERANCE_M
    #: the paper's: pairs seen over 1 m apart in depth are not compared
    max_depth_difference_m: float = association.MAX_DEPTH_DIFFERENCE_M
    #: None: a segment joins every class one of its pairs passes with, and so joins them
    #: (single linkage, the paper's connected components). A share: it joins a class, and
    #: two classes become one, only when at least this share of the pairs compared
    #: between them pass (average linkage). Not the default: on generated worlds the
    #: views of one class pass in few of their pairs (a print box's sides look unalike),
    #: and 0.5 split them (docs/benchmarks.md, tenth stop)
    min_support: float | None = None
    #: two round segments' widths differ when more apart than this many standard errors
    #: of their difference (the sensor's depth noise and a pixel at each one's range)
    size_sigmas: float = 3.0
    #: a pair passes only if the heights of the two objects (as their instances' views
    #: agree on them, ``consensus_height``) are within this many standard errors
    height_sigmas: float = association.HEIGHT_SIGMAS

    def accepts(self, scores: association.ClassScores) -> bool:
        """The pair passes H, V and F."""
        return (
            scores.histogram <= self.histogram
            and scores.dimension_ratio >= self.dimension_ratio
            and scores.vfh <= self.vfh
        )


@dataclass(frozen=True)
class AssociationRules:
    instance: InstanceRules = field(default_factory=InstanceRules)
    classes: ClassRules = field(default_factory=ClassRules)


# -- instances ---------------------------------------------------------------------------
def histogram_gate(shared_fraction: float, rules: InstanceRules) -> float:
    """The appearance gate of an instance pair: looser when the voxels overlap strongly."""
    return rules.max_histogram_strong if shared_fraction >= rules.strong_overlap else (
        rules.max_histogram)  # fmt: skip


def similar_height(
    a: Height, b: Height, top_a: float | None, top_b: float | None, rules: InstanceRules
) -> bool:
    """Heights above the plane that agree within their errors, or tops in the map frame
    that do (two views measured against different planes: ``association.HEIGHT_SIGMAS``)."""
    if heights_agree(a, b, rules.height_sigmas):
        return True
    if top_a is None or top_b is None:
        return False
    return abs(top_a - top_b) <= rules.height_sigmas * float(np.hypot(a.sigma, b.sigma))


def same_instance(
    overlaps: bool,
    histogram: float,
    shared_fraction: float,
    heights: tuple[Height, Height],
    tops: tuple[float | None, float | None],
    lower_top_hidden: bool,
    rules: InstanceRules,
) -> bool:
    """An instance edge: the voxels overlap after ICP, the two look alike, and they reach
    the same height (unless the shorter one's top is hidden: then its height is a bound).
    ``heights``: the new view's, and the candidate's instance's as its views agree on it
    (``consensus_height``; the candidate view's own without them)."""
    if not overlaps or histogram > histogram_gate(shared_fraction, rules):
        return False
    return lower_top_hidden or similar_height(*heights, *tops, rules)


# -- classes -----------------------------------------------------------------------------
def size_sigma_m(depth_m: float, fx: float) -> float:
    """Standard error of an extent measured at this range: each of its two ends is where
    a pixel's footprint p falls (p / sqrt(12) each), along the line of sight the sensor's
    depth noise; in quadrature. At 1 m and 262 px focal length: 2.4 mm."""
    pixel = depth_m / max(fx, 1e-6)
    sigma_z = float(depth_sigma_m(np.array([depth_m]))[0])
    return float(np.sqrt(2 * pixel**2 / 12 + sigma_z**2))


def comparable(
    dims_a: tuple[float, float, float],
    depth_a: float,
    flatness_a: float | None,
    dims_b: tuple[float, float, float],
    depth_b: float,
    flatness_b: float | None,
    rules: ClassRules,
    fx: float | None = None,
) -> bool:
    """Whether two segments are scored as a class pair at all: each dimension within the
    ratio V, viewing depths within 1 m (Mason VI-B), heights within the tolerance, not one
    flat-sided and one round (``same_side_shape``; None: not known), and, two round ones
    with ``fx`` (the focal length in pixels the points were measured at) given, of the
    same width within the sensor's noise (``same_width``)."""
    if not (
        association.dimension_ratio(dims_a, dims_b) >= rules.dimension_ratio
        and abs(depth_a - depth_b) <= rules.max_depth_difference_m
        and abs(dims_a[0] - dims_b[0]) <= rules.height_tolerance_m
        and same_side_shape(flatness_a, flatness_b, rules.flatness_split)
    ):
        return False
    if fx is None or not (is_round(flatness_a, rules) and is_round(flatness_b, rules)):
        return True
    return same_width(dims_a[1], depth_a, dims_b[1], depth_b, fx, rules)


def is_round(flatness: float | None, rules: ClassRules) -> bool:
    """A round segment (cylinder, sphere, bottle, mug: ``worker.sides``)."""
    split = rules.flatness_split
    return flatness is not None and split is not None and flatness < split


def same_width(
    width_a: float, depth_a: float, width_b: float, depth_b: float, fx: float, rules: ClassRules
) -> bool:
    """Whether two round segments' widths agree within ``size_sigmas`` standard errors of
    their difference. A round object's width is its diameter from every side (the
    silhouette of a cylinder or sphere), so unlike a box's it does not depend on the view:
    two cylinders 9 and 10.5 cm across, which the ratio V (0.84) takes for one size, are
    two at 1 m, where the difference of two widths is known to about 3.4 mm. (A box's
    width is the side it shows: only V applies to it.)"""
    sigma = float(np.hypot(size_sigma_m(depth_a, fx), size_sigma_m(depth_b, fx)))
    return abs(width_a - width_b) <= rules.size_sigmas * sigma


def same_class_height(a: Height | None, b: Height | None, rules: ClassRules) -> bool:
    """Whether two objects' heights allow one class (True when one is not known: its top
    was never seen). Two members of one class are one size: unlike a single pair's 1 cm
    tolerance (``comparable``), this compares what each object's views agree on, so that
    a class does not take in, pair by pair, a copy 10 % shorter (issue 21)."""
    return a is None or b is None or heights_agree(a, b, rules.height_sigmas)


def supported(votes: Iterable[bool], rules: ClassRules) -> bool:
    """Whether enough of the pairs compared between two groups pass: one (single
    linkage) or ``min_support`` of them (average linkage)."""
    votes = list(votes)
    if rules.min_support is None:
        return any(votes)
    return bool(votes) and sum(votes) >= rules.min_support * len(votes)


def choose_classes(
    votes: dict[int, list[bool]],
    linked: dict[tuple[int, int], list[bool]],
    rules: ClassRules,
) -> set[int]:
    """The classes a new segment joins, from its class pairs grouped by class (``votes``:
    class id -> passed per pair compared) and the pairs compared between the members of
    two such classes (``linked``, keyed (low id, high id)): the classes that support it;
    of those, the best supported (most passing, then the older id) and the ones linked to
    it by average linkage. Empty: the segment starts a class of its own (or stays in its
    instance's)."""
    backing = {c: v for c, v in votes.items() if supported(v, rules)}
    if not backing:
        return set()
    best = max(backing, key=lambda c: (sum(backing[c]) / len(backing[c]), sum(backing[c]), -c))
    chosen = {best}
    for c in backing:
        if c != best and supported(linked.get((min(c, best), max(c, best)), []), rules):
            chosen.add(c)
    return chosen


def average_linkage(
    labels: np.ndarray, pairs: np.ndarray, passed: np.ndarray, min_support: float
) -> np.ndarray:
    """Batch form of the class rule: start from the groups ``labels`` (a segment's
    instance) and join, best supported first, two groups whose compared pairs (``pairs``,
    (m, 2) segment indices; ``passed`` per pair) pass in at least ``min_support`` of
    cases, counting the pairs between the groups as they grow (average linkage). Returns
    the new group of each segment (labels of the joined groups: the lowest one)."""
    labels = np.asarray(labels, dtype=np.int64)
    if not len(pairs):
        return labels.copy()
    ga, gb = labels[pairs[:, 0]], labels[pairs[:, 1]]
    between = ga != gb
    lo, hi = np.minimum(ga, gb)[between], np.maximum(ga, gb)[between]
    tally: dict[int, dict[int, list[int]]] = {}
    for a, b, ok in zip(lo.tolist(), hi.tolist(), passed[between].tolist(), strict=True):
        for x, y in ((a, b), (b, a)):
            counts = tally.setdefault(x, {}).setdefault(y, [0, 0])
            counts[0] += int(ok)
            counts[1] += 1
    parent: dict[int, int] = {}

    def root(a: int) -> int:
        while parent.get(a, a) != a:
            a = parent[a]
        return a

    heap = [(-p / t, -t, a, b) for a, nb in tally.items() for b, (p, t) in nb.items()
            if a < b and p >= min_support * t]  # fmt: skip
    heapq.heapify(heap)
    while heap:
        score, total, a, b = heapq.heappop(heap)
        if root(a) != a or root(b) != b or b not in tally.get(a, {}):
            continue
        p, t = tally[a][b]
        if (-score, -total) != (p / t, t):
            continue  # stale: the tally changed since
        keep, gone = min(a, b), max(a, b)
        parent[gone] = keep
        for c, (pc, tc) in tally.pop(gone, {}).items():
            tally[c].pop(gone, None)
            if c == keep:
                continue
            counts = tally[keep].setdefault(c, [0, 0])
            counts[0] += pc
            counts[1] += tc
            tally[c][keep] = counts
        tally[keep].pop(gone, None)
        for c, (pc, tc) in tally[keep].items():
            if pc >= min_support * tc:
                heapq.heappush(heap, (-pc / tc, -tc, min(keep, c), max(keep, c)))
    return np.array([root(int(g)) for g in labels], dtype=np.int64)
