"""The K-means baseline of Mason 2012 Table II: each segment's normalised word counts as a
multinomial, clustered by total variation distance, given the true number of clusters.

Simplification (said in the paper's terms: "K-means ... according to total variation
distance"): assignment uses the TV distance 0.5 * |p - q|_1; the update step takes the mean
of the members' distributions, as Lloyd's algorithm does, though the exact TV minimiser is
the coordinate-wise median. k-means++ seeding with TV distances, best of ``n_init`` runs by
total TV distance.
"""

from __future__ import annotations

import numpy as np


def tv_distances(p: np.ndarray, centres: np.ndarray) -> np.ndarray:
    """(n, k) total variation distances between rows of p and of centres."""
    return 0.5 * np.abs(p[:, None, :] - centres[None, :, :]).sum(axis=2)


def _normalise(x: np.ndarray) -> np.ndarray:
    x = np.asarray(x, dtype=np.float64)
    s = x.sum(axis=1, keepdims=True)
    return np.divide(x, s, out=np.full_like(x, 1.0 / max(x.shape[1], 1)), where=s > 0)


def kmeans_tv(
    x: np.ndarray,
    k: int,
    *,
    rng: np.random.Generator | int | None = None,
    n_init: int = 10,
    max_iter: int = 100,
) -> np.ndarray:
    """Cluster labels (0..k-1) of the rows of the counts matrix ``x``."""
    p = _normalise(np.asarray(x))
    n = len(p)
    if not 1 <= k <= max(n, 1):
        raise ValueError(f"k must be in [1, {n}]")
    gen = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
    best, best_cost = np.zeros(n, np.int64), np.inf
    for _ in range(n_init):
        centres = [p[gen.integers(n)]]
        for _ in range(1, k):  # k-means++ with TV distance
            d = tv_distances(p, np.array(centres)).min(axis=1) ** 2
            total = d.sum()
            i = gen.choice(n, p=d / total) if total > 0 else gen.integers(n)
            centres.append(p[i])
        c = np.array(centres)
        labels = np.full(n, -1)
        for _ in range(max_iter):
            new = tv_distances(p, c).argmin(axis=1)
            if np.array_equal(new, labels):
                break
            labels = new
            for j in range(k):
                members = p[labels == j]
                if len(members):
                    c[j] = members.mean(axis=0)
        cost = tv_distances(p, c)[np.arange(n), labels].sum()
        if cost < best_cost:
            best, best_cost = labels.astype(np.int64), cost
    return best
