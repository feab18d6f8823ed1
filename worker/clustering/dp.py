"""The Dirichlet-process tracker of Mason 2012 Sec. VIII: a DP mixture of multinomials over
visual words, clustered at the level of segments by collapsed Gibbs sampling (Neal 2000,
Algorithm 3, with the paper's change that all words of a segment come from one component).
``DPMultinomialMixture`` says how a flip is drawn, how theta is read and how each segment's
modal cluster is kept; the kernel is compiled with numba."""

from __future__ import annotations

import time
from typing import Literal

import numpy as np
from numba import njit
from scipy.sparse import csr_matrix, issparse
from scipy.special import gammaln

MG_SLOTS = 8


@njit(cache=True, nogil=True)
def _log_weights(
    m: int,
    indptr: np.ndarray,
    words: np.ndarray,
    counts: np.ndarray,
    ncw: np.ndarray,
    nc: np.ndarray,
    nseg: np.ndarray,
    active: np.ndarray,
    n_active: int,
    lg_b: np.ndarray,
    lg_a: np.ndarray,
    log_alpha: float,
    by_words: bool,
    out: np.ndarray,
) -> None:
    """Unnormalised log probabilities of segment m (already removed from its cluster) for
    each of the ``n_active`` live clusters, then for a new one (``out[n_active]``)."""
    start, end = indptr[m], indptr[m + 1]
    n_m = 0
    for j in range(start, end):
        n_m += counts[j]
    for k in range(n_active):
        c = active[k]
        s = lg_a[nc[c]] - lg_a[nc[c] + n_m]
        for j in range(start, end):
            w = words[j]
            x = ncw[c, w]
            s += lg_b[x + counts[j]] - lg_b[x]
        weight = nc[c] if by_words else nseg[c]
        out[k] = np.log(max(weight, 1e-300)) + s
    s = lg_a[0] - lg_a[n_m]
    for j in range(start, end):
        s += lg_b[counts[j]] - lg_b[0]
    out[n_active] = log_alpha + s


@njit(cache=True, nogil=True)
def _gibbs(
    indptr: np.ndarray,
    words: np.ndarray,
    counts: np.ndarray,
    n_words: int,
    lg_b: np.ndarray,
    lg_a: np.ndarray,
    log_alpha: float,
    by_words: bool,
    n_scans: int,
    burn_in: int,
    seed: int,
    mg_id: np.ndarray,
    mg_cnt: np.ndarray,
) -> int:
    """Run the sampler; fills the per-segment mode summaries; returns the final number of
    live clusters."""
    np.random.seed(seed)
    m_total = len(indptr) - 1
    ncw = np.zeros((m_total, n_words), np.int64)
    nc = np.zeros(m_total, np.int64)
    nseg = np.zeros(m_total, np.int64)
    z = np.arange(m_total)  # storage slot of each segment's cluster
    name = np.arange(m_total)  # never-reused name of the cluster in each slot
    next_name = m_total
    active = np.arange(m_total)
    pos = np.arange(m_total)  # index of a slot in ``active``
    n_active = m_total
    free = np.zeros(m_total, np.int64)
    n_free = 0
    for m in range(m_total):
        for j in range(indptr[m], indptr[m + 1]):
            ncw[m, words[j]] += counts[j]
            nc[m] += counts[j]
        nseg[m] = 1
    logp = np.zeros(m_total + 1)
    for scan in range(n_scans):
        for m in range(m_total):
            c = z[m]
            for j in range(indptr[m], indptr[m + 1]):
                ncw[c, words[j]] -= counts[j]
                nc[c] -= counts[j]
            nseg[c] -= 1
            if nseg[c] == 0:  # the slot becomes free
                k = pos[c]
                last = active[n_active - 1]
                active[k] = last
                pos[last] = k
                n_active -= 1
                free[n_free] = c
                n_free += 1
            _log_weights(
                m, indptr, words, counts, ncw, nc, nseg, active, n_active,
                lg_b, lg_a, log_alpha, by_words, logp,
            )  # fmt: skip
            top = logp[0]
            for k in range(1, n_active + 1):
                if logp[k] > top:
                    top = logp[k]
            total = 0.0
            for k in range(n_active + 1):
                logp[k] = np.exp(logp[k] - top)
                total += logp[k]
            r = np.random.random() * total
            k = 0
            acc = logp[0]
            while acc < r and k < n_active:
                k += 1
                acc += logp[k]
            if k == n_active:  # a new cluster in a free slot, with a new name
                n_free -= 1
                c = free[n_free]
                active[n_active] = c
                pos[c] = n_active
                n_active += 1
                name[c] = next_name
                next_name += 1
            else:
                c = active[k]
            z[m] = c
            for j in range(indptr[m], indptr[m + 1]):
                ncw[c, words[j]] += counts[j]
                nc[c] += counts[j]
            nseg[c] += 1
            if scan >= burn_in:  # Misra-Gries summary of the segment's cluster names
                label = name[c]
                done = False
                for s in range(mg_id.shape[1]):
                    if mg_id[m, s] == label:
                        mg_cnt[m, s] += 1
                        done = True
                        break
                if not done:
                    for s in range(mg_id.shape[1]):
                        if mg_cnt[m, s] == 0:
                            mg_id[m, s] = label
                            mg_cnt[m, s] = 1
                            done = True
                            break
                if not done:
                    for s in range(mg_id.shape[1]):
                        mg_cnt[m, s] -= 1
    return n_active


def _tables(counts: np.ndarray, n_words: int, beta: float) -> tuple[np.ndarray, np.ndarray]:
    total = int(counts.sum())
    lg_b = gammaln(np.arange(total + 2, dtype=np.float64) + beta)
    lg_a = gammaln(np.arange(total + 2, dtype=np.float64) + n_words * beta)
    return lg_b, lg_a


def _csr(x: object) -> csr_matrix:
    m = csr_matrix(x) if not issparse(x) else x.tocsr()  # type: ignore[attr-defined]
    m.sum_duplicates()
    if m.nnz and (m.data < 0).any():
        raise ValueError("word counts must be non-negative")
    return m


class DPMultinomialMixture:
    """Mason 2012's DP tracker: ``fit(X)`` on bags of words (segments x words counts, dense
    or sparse), then ``labels_`` (0..k-1, in order of first appearance).

    Flipping segment m assigns it to an existing cluster c with probability proportional to

        W_{-m,c} * p(s_m | words of the other segments in c)

    and to a new cluster with probability proportional to ``alpha * p(s_m | prior)``, where p is
    the Dirichlet-multinomial predictive of the segment's bag of words,

        p(x | N) = Gamma(A) / Gamma(A + n) * prod_w Gamma(N_w + b + x_w) / Gamma(N_w + b),

    with b = theta / W per word, A = sum_w (N_w + b), n = sum_w x_w (the multinomial
    coefficient is the same for every choice and cancels). The paper weights a cluster by the
    number of visual words on its other segments (``prior_weight="words"``, the default);
    Neal's Algorithm 3 by the number of segments (``"segments"``). theta is read as the total
    mass of the symmetric Dirichlet base measure (b = theta / W = 0.4 per word for the paper's
    theta = 100, W = 250): the paper does not say which reading it used, and with b = 100 per
    word every cluster's predictive is close to uniform, so words could not separate objects.

    Initial sample (1, 2, ..., M) as in the paper; each scan flips every segment in turn; each
    segment ends in its modal cluster over the samples after burn-in. Cluster names are never
    reused, so "the same cluster" means the same across samples (the paper's argument for the
    per-segment mode). The mode is kept with a Misra-Gries summary of 8 counters per segment,
    exact whenever the modal cluster holds more than 1/9 of the segment's samples.

    Speed: every Gamma ratio with an integer offset is a difference of two entries of a table
    of lgamma(k + b) (and of lgamma(k + W b)), so a flip costs K x nnz table reads for K live
    clusters and a segment with nnz distinct words; the kernel is compiled with numba.
    """

    def __init__(
        self,
        alpha: float = 9.0,
        theta: float = 100.0,
        n_scans: int = 5000,
        *,
        burn_in: int | None = None,
        rng: np.random.Generator | int | None = None,
        prior_weight: Literal["words", "segments"] = "words",
    ) -> None:
        if alpha <= 0 or theta <= 0:
            raise ValueError("alpha and theta must be positive")
        if n_scans < 1:
            raise ValueError("n_scans must be at least 1")
        self.alpha, self.theta, self.n_scans = float(alpha), float(theta), int(n_scans)
        self.burn_in = n_scans // 5 if burn_in is None else int(burn_in)
        if not 0 <= self.burn_in < self.n_scans:
            raise ValueError("burn_in must be in [0, n_scans)")
        self.rng = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
        if prior_weight not in ("words", "segments"):
            raise ValueError("prior_weight must be 'words' or 'segments'")
        self.prior_weight = prior_weight
        self.labels_: np.ndarray = np.zeros(0, np.int64)
        self.n_clusters_ = 0
        self.flips_ = 0
        self.seconds_ = 0.0

    @property
    def flips_per_second_(self) -> float:
        return self.flips_ / self.seconds_ if self.seconds_ else 0.0

    def fit(self, x: object) -> DPMultinomialMixture:
        m = _csr(x)
        n_seg, n_words = m.shape
        beta = self.theta / n_words
        data = m.data.astype(np.int64)
        lg_b, lg_a = _tables(data, n_words, beta)
        mg_id = np.full((n_seg, MG_SLOTS), -1, np.int64)
        mg_cnt = np.zeros((n_seg, MG_SLOTS), np.int64)
        seed = int(self.rng.integers(0, 2**31 - 1))
        start = time.perf_counter()
        _gibbs(
            m.indptr.astype(np.int64), m.indices.astype(np.int64), data, n_words, lg_b, lg_a,
            float(np.log(self.alpha)), self.prior_weight == "words", self.n_scans,
            self.burn_in, seed, mg_id, mg_cnt,
        )  # fmt: skip
        self.seconds_ = time.perf_counter() - start
        self.flips_ = n_seg * self.n_scans
        modal = mg_id[np.arange(n_seg), np.argmax(mg_cnt, axis=1)] if n_seg else mg_id[:, 0]
        _, first = np.unique(modal, return_index=True)
        rank = {int(modal[i]): r for r, i in enumerate(sorted(first))}
        self.labels_ = np.array([rank[int(v)] for v in modal], dtype=np.int64)
        self.n_clusters_ = len(rank)
        return self

    def conditional(self, x: object, z: np.ndarray, m: int) -> np.ndarray:
        """The sampler's probabilities for flipping segment m given the other segments'
        clusters ``z`` (ints): one per distinct cluster of the others, in increasing id
        order, then a new cluster. Exposes the compiled kernel for testing."""
        mat = _csr(x)
        n_seg, n_words = mat.shape
        beta = self.theta / n_words
        data = mat.data.astype(np.int64)
        lg_b, lg_a = _tables(data, n_words, beta)
        others = sorted({int(c) for i, c in enumerate(z) if i != m})
        slot = {c: k for k, c in enumerate(others)}
        ncw = np.zeros((max(len(others), 1), n_words), np.int64)
        nc = np.zeros(max(len(others), 1), np.int64)
        nseg = np.zeros(max(len(others), 1), np.int64)
        dense = mat.toarray()
        for i in range(n_seg):
            if i != m:
                k = slot[int(z[i])]
                ncw[k] += dense[i]
                nc[k] += dense[i].sum()
                nseg[k] += 1
        out = np.zeros(len(others) + 1)
        _log_weights(
            m, mat.indptr.astype(np.int64), mat.indices.astype(np.int64), data, ncw, nc, nseg,
            np.arange(len(others), dtype=np.int64), len(others), lg_b, lg_a,
            float(np.log(self.alpha)), self.prior_weight == "words", out,
        )  # fmt: skip
        p = np.exp(out - out.max())
        return p / p.sum()
