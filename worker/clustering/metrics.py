"""Clustering quality over labelled segments, as pure functions (used by the sweep, the
clustering versions' metrics and the benchmarks).

- Mason 2014 Sec. VII: over pairs (s, t) of labelled segments, classwise precision (of the
  associated pairs, the fraction in the same true class), intra-instance recall (of the
  pairs in the same true instance, the fraction associated) and inter-instance recall (of
  the pairs in the same true class but different instances, the fraction associated).
- Pairwise precision/recall/F of a clustering against a truth (Mason 2012 Sec. IX-B) and
  the adjusted Rand index.

Pair counts come from contingency tables, so n segments cost O(n), not O(n^2).
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Hashable, Sequence
from dataclasses import dataclass

from sklearn.metrics import adjusted_rand_score


def _pairs(n: int) -> int:
    return n * (n - 1) // 2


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
