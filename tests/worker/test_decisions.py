"""The association decisions as pure functions (``worker.decisions``) on constructed
descriptors and votes: no store, no ICP."""

from __future__ import annotations

import numpy as np
import pytest

from worker.decisions import (
    CLASS_PRIOR_SCALE,
    MIN_CONSENSUS_SIGMA_M,
    ClassRules,
    InstanceRules,
    average_linkage,
    choose_classes,
    comparable,
    consensus_height,
    noise_scale,
    same_class_height,
    same_instance,
    same_width,
    size_sigma_m,
    supported,
    view_height,
)
from worker.descriptors import top_of

RULES = ClassRules(min_support=0.5)  # average linkage


def test_the_default_class_rule_is_single_linkage():
    # one passing pair joins, as the paper's connected components (Mason 2014 Sec. VI-B)
    assert ClassRules().min_support is None
    assert supported([True, False, False], ClassRules())
    assert not supported([False], ClassRules()) and not supported([], ClassRules())


def test_a_chain_of_single_pairs_does_not_join_three_classes():
    # a new segment S passes with one member of class 1 (of three compared) and with both
    # compared members of class 2; the two classes' own members are compared and fail
    votes = {1: [True, False, False], 2: [True, True]}
    assert choose_classes(votes, {(1, 2): [False, False, False, False]}, RULES) == {2}
    # ... when most of class 1 backs it too, and the classes are alike, all three join
    votes = {1: [True, True, False], 2: [True, True]}
    assert choose_classes(votes, {(1, 2): [True, True, False]}, RULES) == {1, 2}
    assert choose_classes(votes, {(1, 2): [True, False, False]}, RULES) == {2}
    assert choose_classes({1: [False]}, {}, RULES) == set()


def test_the_batch_rule_joins_groups_by_the_share_of_passing_pairs():
    # groups 0 = {0, 1}, 1 = {2}, 2 = {3}; A ~ B by 2 of 2 pairs, B ~ C by 1 of 3, A ~ C by
    # none of 2: A and B join, C stays apart although one pair links it to B
    labels = np.array([0, 0, 1, 2])
    pairs = np.array([[0, 2], [1, 2], [2, 3], [2, 3], [2, 3], [0, 3], [1, 3]])
    passed = np.array([True, True, True, False, False, False, False])
    out = average_linkage(labels, pairs, passed, RULES.min_support)
    assert out[0] == out[1] == out[2] != out[3]
    # with a share of a fifth, A + B and C join: 1 of the 5 pairs between them passes
    loose = average_linkage(labels, pairs, passed, 0.2)
    assert len(set(loose.tolist())) == 1


def test_support_is_a_share_of_the_pairs_compared():
    assert supported([True, False], RULES) and not supported([True, False, False], RULES)
    assert not supported([], RULES)


def test_two_cylinders_fifteen_percent_apart_at_one_metre_are_two_classes():
    fx, round_ = 262.5, 0.35  # 320x240; side flatness of a cylinder (worker/sides.py)
    a = (0.12, 0.090, 0.045)  # height, width, depth of the view
    b = (0.12, 0.1035, 0.052)  # 15% wider: the ratio V (0.84) takes them for one size
    assert comparable(a, 1.0, round_, b, 1.0, round_, RULES)  # without the sensor's noise
    assert not comparable(a, 1.0, round_, b, 1.0, round_, RULES, fx=fx)
    assert not same_width(a[1], 1.0, b[1], 1.0, fx, RULES)
    # 4 mm apart at 1 m is noise; 15 mm apart at 3 m too (the pixel there is 11 mm)
    assert comparable(a, 1.0, round_, (0.12, 0.094, 0.047), 1.0, round_, RULES, fx=fx)
    assert same_width(a[1], 3.0, b[1], 3.0, fx, RULES)
    assert size_sigma_m(2.0, fx) > size_sigma_m(1.0, fx)  # farther, coarser
    # boxes show one side or another: their widths keep the ratio V only
    flat = 0.8
    assert comparable(a, 1.0, flat, b, 1.0, flat, RULES, fx=fx)


def test_the_same_mug_seen_from_two_sides_joins_one_class():
    # the handle shows from the side only: front and side are too unlike in width to be
    # compared (ratio 0.77 < V), and only compared pairs vote; a three-quarter view is
    # compared with both and passes, so a side view joins the class of the other two
    front, quarter, side = (0.10, 0.085, 0.080), (0.10, 0.095, 0.08), (0.10, 0.11, 0.082)
    assert not comparable(front, 1.2, None, side, 1.4, None, RULES)
    assert comparable(quarter, 1.3, None, side, 1.4, None, RULES)
    votes = {7: [True for m in (front, quarter) if comparable(m, 1.2, None, side, 1.4, None,
                                                                RULES)]}  # fmt: skip
    assert votes == {7: [True]} and choose_classes(votes, {}, RULES) == {7}
    # a mug is round: its width is wider by the handle from the side (1-2 cm in the
    # simulator's views, over the noise), so such a view is not compared with the views
    # without it, only with those that show it; the class holds on the pairs compared
    fx, mug = 262.5, 0.38
    views = [(0.10, 0.085, 0.08), (0.10, 0.087, 0.08), (0.10, 0.105, 0.08), (0.10, 0.086, 0.08)]
    new = (0.10, 0.088, 0.08)
    compared = [comparable(v, 1.2, mug, new, 1.2, mug, RULES, fx=fx) for v in views]
    assert compared == [True, True, False, True]
    votes = {7: [True] * sum(compared)}
    assert choose_classes(votes, {}, RULES) == {7}
    assert not comparable(front, 1.2, None, (0.13, 0.09, 0.08), 1.4, None, RULES)  # taller


@pytest.mark.parametrize(
    ("overlaps", "histogram", "shared", "heights", "hidden", "expected"),
    [
        (True, 0.2, 0.2, (0.100, 0.108), False, True),  # within the noise of two views
        (True, 0.2, 0.2, (0.100, 0.115), False, False),  # 1.5 cm: another object at 1 m
        (False, 0.0, 0.9, (0.10, 0.10), False, False),  # no overlap: never
        (True, 0.42, 0.2, (0.10, 0.10), False, False),  # looks different, weak overlap
        (True, 0.42, 0.5, (0.10, 0.10), False, True),  # ... strong overlap: looser gate
        (True, 0.2, 0.5, (0.10, 0.30), False, False),  # another height: another object
        (True, 0.2, 0.5, (0.10, 0.30), True, True),  # ... unless the shorter top is hidden
    ],
)
def test_same_instance(overlaps, histogram, shared, heights, hidden, expected):
    seen = (view_height(heights[0], 1.0), view_height(heights[1], 1.0))
    got = same_instance(overlaps, histogram, shared, seen, (None, None), hidden, InstanceRules())
    assert got == expected


def test_the_height_views_agree_on_is_their_median_with_a_smaller_error():
    one = view_height(0.0740, 2.0)
    agreed = consensus_height([(0.0740, 2.0), (0.0742, 2.0), (0.0738, 2.0), (0.0900, 2.0)])
    assert agreed is not None and agreed.value == pytest.approx(0.0741)
    # 1.25 sigma / sqrt(4): the median of four views, too few to measure their own noise
    assert agreed.scale == 1.0 and agreed.sigma == pytest.approx(1.25 * one.sigma / 2)
    assert consensus_height([]) is None
    assert consensus_height([(0.07, 1.0)]) == view_height(0.07, 1.0)
    assert consensus_height([(0.07, 1.0)], prior_scale=0.5) == view_height(0.07, 1.0, 0.5)
    # never below the floor common to all views (plane fits)
    many = consensus_height([(0.07, 0.8)] * 16)
    assert many is not None and many.sigma == pytest.approx(MIN_CONSENSUS_SIGMA_M)


def test_views_that_scatter_more_than_the_model_widen_its_error():
    # a real object's views (the kitchen's: 5-10 mm apart at 1.2 m) against the model
    model = view_height(0.09, 1.2).sigma
    rng = np.random.default_rng(0)
    views = [(0.09 + float(e), 1.2) for e in rng.normal(0, 2 * model, 12)]
    agreed = consensus_height(views)
    assert agreed is not None and 1.3 < agreed.scale < 3.0
    assert noise_scale([views, views[:3]]) == agreed.scale  # 3 views: too few to count
    assert noise_scale([views[:3]]) == 1.0


def test_a_class_takes_no_copy_of_another_height():
    # a grey box (74 mm, as 16 views agree) and its copy 12 % smaller (65 mm): one pair of
    # their views passes H, V and F and is 9 mm apart, within a pair's 1 cm tolerance
    box = consensus_height([(0.074, 1.5)] * 16)
    copy = consensus_height([(0.065, 1.5)] * 16)
    assert comparable((0.074, 0.17, 0.12), 1.5, 0.8, (0.065, 0.15, 0.11), 1.5, 0.8, ClassRules())
    assert not same_class_height(box, copy, ClassRules())
    assert same_class_height(box, consensus_height([(0.0745, 2.5)]), ClassRules())
    assert same_class_height(box, None, ClassRules())  # a top never seen: no evidence
    # a copy seen once, held to the least noise the sensor shows: apart; at the model's
    # full noise (4.9 mm a view at 1.5 m) it would have joined
    once = consensus_height([(0.065, 1.5)], prior_scale=CLASS_PRIOR_SCALE)
    assert not same_class_height(box, once, ClassRules())
    assert same_class_height(box, consensus_height([(0.065, 1.5)]), ClassRules())


def test_a_box_top_is_its_top_layer_not_its_highest_noisy_point():
    rng = np.random.default_rng(3)
    sigma = 0.004  # a top seen from above at ~2 m
    top = rng.normal(0.074, sigma, 400)
    side = rng.uniform(0.0, 0.074, 300)
    z = np.concatenate([top, side])
    s = np.concatenate([np.full(400, sigma), np.full(300, 0.0005)])
    assert top_of(z) > 0.074 + 2.5 * sigma  # the highest point: ~3 sigma too high
    assert abs(top_of(z, s) - 0.074) < 0.001
    # seen edge-on (a side's rows of pixels 4 mm apart, no vertical noise): the top row
    rows = np.repeat(0.074 - 0.004 * np.arange(18), 20)
    assert top_of(rows, np.zeros(len(rows))) == pytest.approx(0.074)


def test_the_maps_class_rule_reaches_the_worker():
    from models.world import MapSettings
    from worker.jobs.process_frame import pipeline_config

    assert pipeline_config(MapSettings())[1].classes.min_support is None
    average = pipeline_config(MapSettings(class_min_support=0.5))[1]
    assert average.classes.min_support == 0.5
