"""The papers' metrics, as pure functions over labels.

- Segmentation precision/recall with the 50-50 bounding-box rule (Mason 2012): a predicted
  segment is correct if its 2-D box and a true object's box overlap by >= 50% of both.
- Mason 2014 Sec. VII: over pairs (s, t) of labelled segments, classwise precision (of the
  associated pairs, the fraction in the same true class), intra-instance recall (of the
  pairs in the same true instance, the fraction associated) and inter-instance recall (of
  the pairs in the same true class but different instances, the fraction associated).
- Pairwise precision/recall/F of a clustering against a truth, adjusted Rand index.
- Change detection precision/recall.

Pair counts come from contingency tables, so n segments cost O(n), not O(n^2).
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Hashable, Iterable, Sequence
from dataclasses import dataclass

from sklearn.metrics import adjusted_rand_score

Box = tuple[float, float, float, float]  # u0, v0, u1, v1 (exclusive ends)


def _pairs(n: int) -> int:
    return n * (n - 1) // 2


def box_area(b: Box) -> float:
    return max(0.0, b[2] - b[0]) * max(0.0, b[3] - b[1])


def box_intersection(a: Box, b: Box) -> float:
    return box_area((max(a[0], b[0]), max(a[1], b[1]), min(a[2], b[2]), min(a[3], b[3])))


def fifty_fifty(pred: Box, truth: Box) -> bool:
    """Mason 2012: the overlap covers at least half of each box."""
    inter = box_intersection(pred, truth)
    return inter >= 0.5 * box_area(pred) and inter >= 0.5 * box_area(truth) and inter > 0


@dataclass(frozen=True)
class SegmentationScore:
    predicted: int
    correct: int
    objects: int
    found: int

    @property
    def precision(self) -> float:
        return self.correct / self.predicted if self.predicted else 0.0

    @property
    def recall(self) -> float:
        return self.found / self.objects if self.objects else 0.0


def segmentation_score(frames: Iterable[tuple[Sequence[Box], Sequence[Box]]]) -> SegmentationScore:
    """Over frames of (predicted boxes, true object boxes): a prediction is correct if it
    passes the 50-50 rule with some true object; an object is found if some prediction does."""
    predicted = correct = objects = found = 0
    for preds, truths in frames:
        predicted += len(preds)
        objects += len(truths)
        correct += sum(any(fifty_fifty(p, t) for t in truths) for p in preds)
        found += sum(any(fifty_fifty(p, t) for p in preds) for t in truths)
    return SegmentationScore(predicted, correct, objects, found)


@dataclass(frozen=True)
class AssociationScore:
    """Mason 2014 Sec. VII over labelled segments (pair counts and the three rates)."""

    associated_pairs: int
    true_positive_pairs: int
    intra_pairs: int
    intra_associated: int
    inter_pairs: int
    inter_associated: int

    @property
    def classwise_precision(self) -> float:
        return self.true_positive_pairs / self.associated_pairs if self.associated_pairs else 1.0

    @property
    def intra_instance_recall(self) -> float:
        return self.intra_associated / self.intra_pairs if self.intra_pairs else 1.0

    @property
    def inter_instance_recall(self) -> float:
        return self.inter_associated / self.inter_pairs if self.inter_pairs else 1.0


def association_score(
    predicted: Sequence[Hashable], true_instance: Sequence[Hashable], true_class: Sequence[Hashable]
) -> AssociationScore:
    """``predicted[i]`` is segment i's cluster (the connected component it is in);
    ``true_instance``/``true_class`` its labels. Each unordered pair counts once."""
    if not len(predicted) == len(true_instance) == len(true_class):
        raise ValueError("label sequences must have the same length")
    by_pred = Counter(predicted)
    by_pred_class = Counter(zip(predicted, true_class, strict=True))
    by_instance = Counter(true_instance)
    by_pred_instance = Counter(zip(predicted, true_instance, strict=True))
    by_class = Counter(true_class)
    associated = sum(_pairs(n) for n in by_pred.values())
    true_pos = sum(_pairs(n) for n in by_pred_class.values())
    intra = sum(_pairs(n) for n in by_instance.values())
    intra_hit = sum(_pairs(n) for n in by_pred_instance.values())
    same_class = sum(_pairs(n) for n in by_class.values())
    return AssociationScore(
        associated_pairs=associated,
        true_positive_pairs=true_pos,
        intra_pairs=intra,
        intra_associated=intra_hit,
        inter_pairs=same_class - intra,
        inter_associated=true_pos - intra_hit,
    )


@dataclass(frozen=True)
class PairwiseScore:
    precision: float
    recall: float
    f1: float
    ari: float


def pairwise_score(predicted: Sequence[Hashable], truth: Sequence[Hashable]) -> PairwiseScore:
    """Pairwise precision/recall/F of a clustering and its adjusted Rand index."""
    if len(predicted) != len(truth):
        raise ValueError("label sequences must have the same length")
    pred_pairs = sum(_pairs(n) for n in Counter(predicted).values())
    true_pairs = sum(_pairs(n) for n in Counter(truth).values())
    both = sum(_pairs(n) for n in Counter(zip(predicted, truth, strict=True)).values())
    precision = both / pred_pairs if pred_pairs else 1.0
    recall = both / true_pairs if true_pairs else 1.0
    f1 = 2 * precision * recall / (precision + recall) if precision + recall else 0.0
    codes_p = {k: i for i, k in enumerate(dict.fromkeys(predicted))}
    codes_t = {k: i for i, k in enumerate(dict.fromkeys(truth))}
    ari = (
        float(adjusted_rand_score([codes_t[t] for t in truth], [codes_p[p] for p in predicted]))
        if len(truth) > 1
        else 1.0
    )
    return PairwiseScore(precision, recall, f1, ari)


@dataclass(frozen=True)
class ChangeScore:
    predicted: int
    correct: int
    actual: int
    detected: int

    @property
    def precision(self) -> float:
        return self.correct / self.predicted if self.predicted else 0.0

    @property
    def recall(self) -> float:
        return self.detected / self.actual if self.actual else 0.0


def change_score(
    predicted: Iterable[tuple[str, Hashable]], actual: Iterable[tuple[str, Hashable]]
) -> ChangeScore:
    """Changes as (kind, object) pairs: a prediction is correct if the same change happened."""
    pred, truth = list(predicted), set(actual)
    correct = sum(1 for p in pred if p in truth)
    return ChangeScore(len(pred), correct, len(truth), len(truth & set(pred)))
