"""Algorithm ``graph``: rebuild instances and classes from the stored association edges
(Mason 2014 Sec. VI) under new class thresholds, without any new ICP or descriptor work.

Instances are the connected components of the instance edges that passed (voxel overlap
after the cached ICP correction, plus the appearance gate); classes are the components of
the instances joined by the class pairs whose stored scores pass the thresholds
(histogram distance <= H, dimension ratio >= V, VFH chi-squared <= F) and whose two
objects' heights agreed when the worker scored them: their connected
components, or, asked for, by average linkage (``worker.decisions``), by the same rule
as the worker."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from worker.decisions import ClassRules, average_linkage


@dataclass(frozen=True)
class EdgeSet:
    """A map's evaluated pairs, as indices into its segment list."""

    n: int
    instance: np.ndarray  # (k, 2) int: passed instance edges
    class_pairs: np.ndarray  # (m, 2) int
    histogram: np.ndarray  # (m,) histogram distance (inf if not computed)
    dimension_ratio: np.ndarray  # (m,)
    vfh: np.ndarray  # (m,) chi-squared
    #: (m,) the two objects' heights agreed when the pair was scored
    #: (``worker.decisions.same_class_height``, which the thresholds do not change); None:
    #: all did
    heights_agree: np.ndarray | None = None

    def restricted(self, keep: np.ndarray) -> EdgeSet:
        """The edges among the segments ``keep`` (bool mask), re-indexed."""
        index = np.cumsum(keep) - 1
        ins = (
            self.instance[keep[self.instance].all(axis=1)] if len(self.instance) else self.instance
        )
        mask = keep[self.class_pairs].all(axis=1) if len(self.class_pairs) else np.zeros(0, bool)
        return EdgeSet(
            int(keep.sum()),
            index[ins],
            index[self.class_pairs[mask]],
            self.histogram[mask],
            self.dimension_ratio[mask],
            self.vfh[mask],
            None if self.heights_agree is None else self.heights_agree[mask],
        )


def components(n: int, pairs: np.ndarray) -> np.ndarray:
    """Component label (0..c-1) of each of n nodes under undirected ``pairs``."""
    if n == 0:
        return np.zeros(0, dtype=np.int64)
    pairs = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    _, labels = connected_components(graph, directed=False)
    return labels.astype(np.int64)


def passing(edges: EdgeSet, histogram: float, dimension_ratio: float, vfh: float) -> np.ndarray:
    """Mask of the class edges that pass (H, V, F) (Mason 2014 Sec. VI-B) and whose two
    objects' heights agreed, as the worker requires."""
    keep = (
        (edges.histogram <= histogram)
        & (edges.dimension_ratio >= dimension_ratio)
        & (edges.vfh <= vfh)
    )
    return keep if edges.heights_agree is None else keep & edges.heights_agree


def rebuild(
    edges: EdgeSet,
    *,
    histogram: float,
    dimension_ratio: float,
    vfh: float,
    min_support: float | None = ClassRules.min_support,
) -> tuple[np.ndarray, np.ndarray]:
    """(instance labels, class labels) of the segments, by the worker's class rule
    (``worker.decisions.ClassRules.min_support``): ``None``, the paper's connected
    components of the passing edges (single linkage); a share, average linkage
    (``worker.decisions.average_linkage``): two groups become one class when at least
    that share of the class pairs scored between them pass.

    Limit (measured nowhere, inherent): the incremental pipeline only scored class pairs
    that its candidate search reached (shape index at the map's V, three per instance),
    so a threshold looser than the one the data was ingested with can add only edges
    that were scored, not every pair that would now pass."""
    instances = components(edges.n, edges.instance)
    keep = passing(edges, histogram, dimension_ratio, vfh)
    if min_support is not None:
        classes = average_linkage(instances, edges.class_pairs, keep, min_support)
        return instances, np.unique(classes, return_inverse=True)[1].astype(np.int64)
    both = np.concatenate([edges.instance.reshape(-1, 2), edges.class_pairs[keep].reshape(-1, 2)])
    return instances, components(edges.n, both)
