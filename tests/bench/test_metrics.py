"""The papers' metrics on hand-made cases with known answers."""

from __future__ import annotations

import pytest

from bench.metrics import (
    association_score,
    change_score,
    fifty_fifty,
    match_one_to_one,
    pairwise_score,
    segmentation_score,
)

# six segments: instances a (3 segments), b (1) of class X; c (2) of class Y
INSTANCE = ["a", "a", "a", "b", "c", "c"]
CLASS = ["X", "X", "X", "X", "Y", "Y"]


def test_perfect_clustering_scores_one_everywhere():
    s = association_score(CLASS, INSTANCE, CLASS)
    assert (s.classwise_precision, s.intra_instance_recall, s.inter_instance_recall) == (1, 1, 1)
    p = pairwise_score(INSTANCE, INSTANCE)
    assert (p.precision, p.recall, p.f1, p.ari) == (1.0, 1.0, 1.0, 1.0)


def test_worked_pair_counts():
    # intra pairs: C(3,2) + C(2,2) = 4; class X pairs C(4,2) = 6 -> inter = 6 - 3 = 3
    s = association_score(CLASS, INSTANCE, CLASS)
    assert (s.intra_pairs, s.inter_pairs, s.associated_pairs) == (4, 3, 7)


def test_merging_two_classes_drops_precision_by_the_expected_amount():
    merged = ["Z"] * 6  # one predicted cluster: C(6,2) = 15 associated pairs
    s = association_score(merged, INSTANCE, CLASS)
    assert s.associated_pairs == 15 and s.true_positive_pairs == 7
    assert s.classwise_precision == pytest.approx(7 / 15)
    assert s.intra_instance_recall == 1.0 and s.inter_instance_recall == 1.0


def test_instance_only_clustering_finds_no_inter_instance_pairs():
    s = association_score(INSTANCE, INSTANCE, CLASS)
    assert s.classwise_precision == 1.0 and s.intra_instance_recall == 1.0
    assert s.inter_instance_recall == 0.0


def test_split_instance_lowers_intra_recall():
    split = ["p", "p", "q", "r", "s", "s"]  # instance a split 2 + 1: 1 of its 3 pairs kept
    s = association_score(split, INSTANCE, CLASS)
    assert s.intra_associated == 2 and s.intra_instance_recall == pytest.approx(2 / 4)


def test_pairwise_precision_recall_and_ari():
    p = pairwise_score(["x", "x", "y", "y"], ["a", "a", "a", "b"])
    # predicted pairs (0,1) right, (2,3) wrong: precision 1/2; true pairs 3: recall 1/3
    assert p.precision == pytest.approx(0.5) and p.recall == pytest.approx(1 / 3)
    assert p.f1 == pytest.approx(2 * 0.5 * (1 / 3) / (0.5 + 1 / 3))
    assert pairwise_score(["x", "y", "z"], ["a", "b", "c"]).ari == pytest.approx(1.0)


def test_fifty_fifty_rule():
    truth = (0, 0, 10, 10)
    assert fifty_fifty((0, 0, 10, 10), truth)
    assert fifty_fifty((0, 0, 10, 6), truth)  # covers 60% of the truth, all of itself
    assert not fifty_fifty((0, 0, 10, 4), truth)  # a partial box under half of the object
    assert not fifty_fifty((0, 0, 20, 20), truth)  # an undersegmentation: truth is 25% of it
    s = segmentation_score([([(0, 0, 10, 6), (50, 50, 60, 60)], [truth, (100, 100, 110, 110)])])
    assert (s.precision, s.recall) == (0.5, 0.5)


def test_one_segment_finds_one_object_however_many_it_passes_with():
    a, b = (0, 0, 10, 10), (2, 0, 12, 10)  # two objects whose boxes overlap by 80%
    s = segmentation_score([([(1, 0, 11, 10)], [a, b])])
    assert (s.correct, s.found, s.precision, s.recall) == (1, 1, 1.0, 0.5)
    loose = segmentation_score([([(1, 0, 11, 10)], [a, b])], one_to_one=False)
    assert (loose.correct, loose.found) == (1, 2)
    # two segments on one object: one is correct, the other counts against precision
    s = segmentation_score([([(0, 0, 10, 10), (0, 0, 10, 9)], [a])])
    assert (s.correct, s.found, s.precision) == (1, 1, 0.5)


def test_matching_is_maximal_not_greedy():
    # prediction 0 passes with both objects, prediction 1 only with object 0: a greedy
    # match of 0 -> 0 would leave object 1 unfound
    t0, t1 = (0, 0, 10, 10), (1, 0, 11, 10)
    p0, p1 = (1, 0, 11, 10), (0, 0, 5, 10)
    assert fifty_fifty(p0, t0) and fifty_fifty(p0, t1) and fifty_fifty(p1, t0)
    assert not fifty_fifty(p1, t1)
    assert sorted(match_one_to_one([p0, p1], [t0, t1])) == [(0, 1), (1, 0)]


def test_change_detection_score():
    truth = [("moved", 1), ("disappeared", 2), ("appeared", 3)]
    s = change_score([("moved", 1), ("appeared", 2), ("appeared", 3), ("moved", 9)], truth)
    assert s.precision == pytest.approx(2 / 4) and s.recall == pytest.approx(2 / 3)
    assert change_score([], truth).recall == 0.0


def test_class_mixes_name_the_true_classes_a_found_class_holds():
    from bench.discovery import class_mixes

    found = [1, 1, 1, 1, 2, 2, 3, None] + [4] * 20 + [4]
    true = [0, 0, 1, 1, 2, 2, 0, 1] + [2] * 20 + [0]
    names = ["box", "bottle", "can"]
    # class 4's single "box" segment is under 5 % of it: not a mix; unsegmented skipped
    assert class_mixes(found, true, names) == [{"box": 2, "bottle": 2}]


def test_class_splits_count_the_found_classes_of_each_true_class():
    from bench.discovery import class_splits

    found = [1, 1, 2, 3, 3, 3, None]
    true = [0, 0, 0, 1, 1, 1, 0]
    assert class_splits(found, true, ["box", "can"]) == {"box": [2, 1]}
