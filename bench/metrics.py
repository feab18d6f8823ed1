"""The papers' metrics, as pure functions over labels.

- Segmentation precision/recall with the 50-50 bounding-box rule (Mason 2012): a predicted
  segment is correct if its 2-D box and a true object's box overlap by >= 50% of both,
  matched one to one.
- Mason 2014 Sec. VII: over pairs (s, t) of labelled segments, classwise precision (of the
  associated pairs, the fraction in the same true class), intra-instance recall (of the
  pairs in the same true instance, the fraction associated) and inter-instance recall (of
  the pairs in the same true class but different instances, the fraction associated).
- Pairwise precision/recall/F of a clustering against a truth, adjusted Rand index.
- Change detection precision/recall.

Pair counts come from contingency tables, so n segments cost O(n), not O(n^2).
"""

from __future__ import annotations

from collections.abc import Hashable, Iterable, Sequence
from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment

from worker.boxes import Box, box_area, box_intersection, fifty_fifty  # noqa: F401  (re-exported)
from worker.clustering.metrics import (  # noqa: F401  (re-exported for the benchmarks)
    AssociationScore,
    PairwiseScore,
    association_score,
    pairwise_score,
)


def _pairs(n: int) -> int:
    return n * (n - 1) // 2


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


def match_one_to_one(preds: Sequence[Box], truths: Sequence[Box]) -> list[tuple[int, int]]:
    """(prediction, truth) index pairs of a largest one-to-one matching under the 50-50
    rule: a segment finds at most one object and an object is found by at most one
    segment (a maximum bipartite matching, so no greedy order decides)."""
    if not preds or not truths:
        return []
    ok = np.array([[fifty_fifty(p, t) for t in truths] for p in preds], dtype=float)
    rows, cols = linear_sum_assignment(-ok)
    return [(int(r), int(c)) for r, c in zip(rows, cols, strict=True) if ok[r, c] > 0]


def segmentation_score(
    frames: Iterable[tuple[Sequence[Box], Sequence[Box]]], *, one_to_one: bool = True
) -> SegmentationScore:
    """Over frames of (predicted boxes, true object boxes), the 50-50 rule (Mason 2012).

    One to one (the default): the matched pairs of ``match_one_to_one`` are the correct
    segments and the found objects. Otherwise, as first measured here, a prediction is
    correct if it passes the rule with some object and an object is found if some
    prediction does, so one segment over two touching objects may find both."""
    predicted = correct = objects = found = 0
    for preds, truths in frames:
        predicted += len(preds)
        objects += len(truths)
        if one_to_one:
            pairs = len(match_one_to_one(preds, truths))
            correct += pairs
            found += pairs
        else:
            correct += sum(any(fifty_fifty(p, t) for t in truths) for p in preds)
            found += sum(any(fifty_fifty(p, t) for p in preds) for t in truths)
    return SegmentationScore(predicted, correct, objects, found)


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
