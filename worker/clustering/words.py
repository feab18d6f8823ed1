"""Visual words (Mason 2012 Sec. VII): K-means (W = 250) over the ORB descriptors of all
segments, each descriptor replaced by its nearest centroid, each segment a bag of words.

ORB descriptors are 256-bit strings; they are clustered as 0/1 vectors in R^256 (squared
Euclidean distance between bit vectors is their Hamming distance), with scikit-learn's
MiniBatchKMeans, as the issue asks.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.sparse import csr_matrix
from sklearn.cluster import MiniBatchKMeans

WORDS = 250
DESCRIPTOR_BYTES = 32


def unpack(descriptors: np.ndarray) -> np.ndarray:
    """(n, 32) uint8 ORB descriptors -> (n, 256) float32 bits."""
    d = np.asarray(descriptors, dtype=np.uint8).reshape(-1, DESCRIPTOR_BYTES)
    return np.unpackbits(d, axis=1).astype(np.float32)


@dataclass(frozen=True)
class Vocabulary:
    centroids: np.ndarray  # (W, 256) float32

    @property
    def size(self) -> int:
        return int(len(self.centroids))

    def words(self, descriptors: np.ndarray) -> np.ndarray:
        """Index of the nearest centroid of each descriptor."""
        bits = unpack(descriptors)
        if not len(bits):
            return np.zeros(0, np.int64)
        d = (bits**2).sum(1)[:, None] - 2 * bits @ self.centroids.T + (self.centroids**2).sum(1)
        return np.asarray(d.argmin(axis=1), dtype=np.int64)

    def bags(self, per_segment: list[np.ndarray]) -> csr_matrix:
        """Segments x words counts."""
        rows, cols = [], []
        for i, desc in enumerate(per_segment):
            w = self.words(desc)
            rows.append(np.full(len(w), i))
            cols.append(w)
        r = np.concatenate(rows) if rows else np.zeros(0, np.int64)
        c = np.concatenate(cols) if cols else np.zeros(0, np.int64)
        m = csr_matrix((np.ones(len(r), np.int64), (r, c)), shape=(len(per_segment), self.size))
        m.sum_duplicates()
        return m


def learn_vocabulary(
    per_segment: list[np.ndarray], n_words: int = WORDS, *, seed: int = 0
) -> Vocabulary:
    """K-means over every descriptor of every segment (fewer words if there are fewer
    distinct descriptors than ``n_words``)."""
    bits = unpack(np.concatenate(per_segment)) if per_segment else np.zeros((0, 256), np.float32)
    distinct = len(np.unique(bits, axis=0)) if len(bits) else 0
    if distinct == 0:
        raise ValueError("no ORB descriptors to learn visual words from")
    k = min(n_words, distinct)
    km = MiniBatchKMeans(n_clusters=k, random_state=seed, batch_size=4096, n_init=3)
    km.fit(bits)
    return Vocabulary(km.cluster_centers_.astype(np.float32))
