"""Image boxes (u0, v0, u1, v1; exclusive ends) and the 50-50 rule of Mason 2012 Sec. IX-A:
two boxes agree when their overlap covers at least half of each. The benchmarks score
segments with it (``bench.metrics``); the backtracking job tells two cuts of one object
with it."""

from __future__ import annotations

from collections.abc import Sequence

Box = Sequence[float]  # u0, v0, u1, v1 (exclusive ends)


def box_area(b: Box) -> float:
    return max(0.0, b[2] - b[0]) * max(0.0, b[3] - b[1])


def box_intersection(a: Box, b: Box) -> float:
    return box_area((max(a[0], b[0]), max(a[1], b[1]), min(a[2], b[2]), min(a[3], b[3])))


def fifty_fifty(pred: Box, truth: Box) -> bool:
    """Mason 2012: the overlap covers at least half of each box."""
    inter = box_intersection(pred, truth)
    return inter >= 0.5 * box_area(pred) and inter >= 0.5 * box_area(truth) and inter > 0
