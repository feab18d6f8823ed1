"""The parameter sweep of Mason 2014 Sec. VII-A over cached pair scores.

For every (V, F) of the grid the class edges that pass V and F are taken in order of
histogram distance and joined one by one into the instance components (union-find); the
classwise precision, intra- and inter-instance recall at each H of the grid come out of
the same pass, because joining two components adds a known number of pairs: |A||B|
associated pairs, of which sum_c A_c B_c are in the same true class and sum_o A_o B_o in
the same true object. So a grid of H x V x F settings costs V x F passes over the edges,
not H x V x F graph rebuilds, and no descriptor is recomputed. The selection rule is the
paper's: the highest inter-instance recall with precision >= 0.98 on the training set;
ties go to the most conservative setting (smallest H, largest V, smallest F).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from worker.clustering.graph import EdgeSet, components

#: The paper's ranges and steps: H 0.01..0.55 by 0.01, V 0.5..1.0 by 0.01, F 1..300 by 10.
PAPER_GRID = {
    "histogram": (0.01, 0.55, 0.01),
    "dimension_ratio": (0.50, 1.00, 0.01),
    "vfh": (1.0, 300.0, 10.0),
}
MIN_PRECISION = 0.98


def grid_values(start: float, stop: float, step: float) -> np.ndarray:
    n = int(np.floor((stop - start) / step + 1e-9)) + 1
    return np.round(start + step * np.arange(n), 6)


@dataclass(frozen=True)
class Labels:
    """Ground truth for some of the segments: index into the segment list, object, class."""

    index: np.ndarray  # (L,) int
    obj: np.ndarray  # (L,) int codes
    cls: np.ndarray  # (L,) int codes


@dataclass(frozen=True)
class SweepResult:
    histogram: np.ndarray  # (nH,)
    dimension_ratio: np.ndarray  # (nV,)
    vfh: np.ndarray  # (nF,)
    precision: np.ndarray  # (nH, nV, nF)
    intra_recall: np.ndarray
    inter_recall: np.ndarray
    settings: int

    def best(self, min_precision: float = MIN_PRECISION) -> tuple[float, float, float] | None:
        """The paper's choice; None if no setting reaches ``min_precision``."""
        ok = self.precision >= min_precision
        if not ok.any():
            return None
        score = np.where(ok, self.inter_recall, -1.0)
        top = score.max()
        h, v, f = np.nonzero(np.isclose(score, top, rtol=0, atol=1e-12) & ok)
        # most conservative: smallest H, then largest V, then smallest F
        order = np.lexsort((f, -v, h))
        k = order[0]
        return (
            float(self.histogram[h[k]]),
            float(self.dimension_ratio[v[k]]),
            float(self.vfh[f[k]]),
        )

    def at(self, h: float, v: float, f: float) -> tuple[float, float, float]:
        i = int(np.argmin(abs(self.histogram - h)))
        j = int(np.argmin(abs(self.dimension_ratio - v)))
        k = int(np.argmin(abs(self.vfh - f)))
        return (
            float(self.precision[i, j, k]),
            float(self.intra_recall[i, j, k]),
            float(self.inter_recall[i, j, k]),
        )


@njit(cache=True, nogil=True)
def _pass(
    parent: np.ndarray,
    size: np.ndarray,
    lab: np.ndarray,
    cls: np.ndarray,
    obj: np.ndarray,
    u: np.ndarray,
    v: np.ndarray,
    h: np.ndarray,
    h_grid: np.ndarray,
    assoc0: float,
    tp0: float,
    intra0: float,
    out_assoc: np.ndarray,
    out_tp: np.ndarray,
    out_intra: np.ndarray,
) -> None:
    """One pass over edges sorted by h; records the pair counts at each grid H."""
    assoc, tp, intra = assoc0, tp0, intra0
    g = 0
    n_grid = len(h_grid)
    for e in range(len(u)):
        while g < n_grid and h[e] > h_grid[g]:
            out_assoc[g], out_tp[g], out_intra[g] = assoc, tp, intra
            g += 1
        if g == n_grid:
            break
        a = u[e]
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        b = v[e]
        while parent[b] != b:
            parent[b] = parent[parent[b]]
            b = parent[b]
        if a == b:
            continue
        if size[a] < size[b]:
            a, b = b, a
        parent[b] = a
        size[a] += size[b]
        if lab[a] > 0 and lab[b] > 0:
            assoc += lab[a] * lab[b]
            for c in range(cls.shape[1]):
                tp += cls[a, c] * cls[b, c]
            for o in range(obj.shape[1]):
                intra += obj[a, o] * obj[b, o]
        lab[a] += lab[b]
        for c in range(cls.shape[1]):
            cls[a, c] += cls[b, c]
        for o in range(obj.shape[1]):
            obj[a, o] += obj[b, o]
    while g < n_grid:
        out_assoc[g], out_tp[g], out_intra[g] = assoc, tp, intra
        g += 1


def _pairs(x: np.ndarray) -> float:
    return float((x * (x - 1) / 2).sum())


def sweep(
    edges: EdgeSet,
    labels: Labels,
    histogram: np.ndarray,
    dimension_ratio: np.ndarray,
    vfh: np.ndarray,
) -> SweepResult:
    """Metrics of every (H, V, F) of the grid on the labelled segments."""
    h_grid = np.sort(np.asarray(histogram, dtype=np.float64))
    v_grid = np.sort(np.asarray(dimension_ratio, dtype=np.float64))
    f_grid = np.sort(np.asarray(vfh, dtype=np.float64))
    inst = components(edges.n, edges.instance)
    nodes = int(inst.max()) + 1 if len(inst) else 0
    n_cls = int(labels.cls.max()) + 1 if len(labels.cls) else 1
    n_obj = int(labels.obj.max()) + 1 if len(labels.obj) else 1
    lab0 = np.zeros(nodes, np.float64)
    cls0 = np.zeros((nodes, n_cls), np.float64)
    obj0 = np.zeros((nodes, n_obj), np.float64)
    node_of = inst[labels.index]
    np.add.at(lab0, node_of, 1.0)
    np.add.at(cls0, (node_of, labels.cls), 1.0)
    np.add.at(obj0, (node_of, labels.obj), 1.0)
    assoc0, tp0, intra0 = _pairs(lab0), _pairs(cls0), _pairs(obj0)
    intra_total = _pairs(np.bincount(labels.obj).astype(np.float64))
    same_class = _pairs(np.bincount(labels.cls).astype(np.float64))
    inter_total = same_class - intra_total

    pu = inst[edges.class_pairs[:, 0]] if len(edges.class_pairs) else np.zeros(0, np.int64)
    pv = inst[edges.class_pairs[:, 1]] if len(edges.class_pairs) else np.zeros(0, np.int64)
    cross = pu != pv
    order = np.argsort(edges.histogram[cross], kind="stable")
    u, v = pu[cross][order], pv[cross][order]
    hh = edges.histogram[cross][order]
    rr = edges.dimension_ratio[cross][order]
    ff = edges.vfh[cross][order]

    shape = (len(h_grid), len(v_grid), len(f_grid))
    assoc, tp, intra = np.zeros(shape), np.zeros(shape), np.zeros(shape)
    for j, vmin in enumerate(v_grid):
        for k, fmax in enumerate(f_grid):
            keep = (rr >= vmin) & (ff <= fmax)
            _pass(
                np.arange(nodes, dtype=np.int64),
                np.ones(nodes, np.int64),
                lab0.copy(),
                cls0.copy(),
                obj0.copy(),
                u[keep],
                v[keep],
                hh[keep],
                h_grid,
                assoc0,
                tp0,
                intra0,
                assoc[:, j, k],
                tp[:, j, k],
                intra[:, j, k],
            )
    with np.errstate(invalid="ignore", divide="ignore"):
        precision = np.where(assoc > 0, tp / np.maximum(assoc, 1), 1.0)
        intra_recall = intra / intra_total if intra_total else np.ones(shape)
        inter_recall = (tp - intra) / inter_total if inter_total else np.ones(shape)
    return SweepResult(
        h_grid,
        v_grid,
        f_grid,
        precision,
        np.asarray(intra_recall),
        np.asarray(inter_recall),
        int(np.prod(shape)),
    )
