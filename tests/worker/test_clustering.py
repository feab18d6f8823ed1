"""Batch clustering algorithms on constructed inputs with known answers: stable ids, graph
rebuild, the parameter sweep, the DP tracker, the K-means baseline, visual words."""

from __future__ import annotations

import itertools
import threading
import time

import numpy as np
import pytest
from scipy.special import gammaln
from sklearn.metrics import adjusted_rand_score

from worker.clustering.dp import DPMultinomialMixture
from worker.clustering.graph import EdgeSet, rebuild
from worker.clustering.kmeans_tv import kmeans_tv
from worker.clustering.stable_ids import restore_ids, stable_ids
from worker.clustering.sweep import Labels, grid_values, sweep
from worker.clustering.words import learn_vocabulary


def ids_from(start: int):
    counter = itertools.count(start)
    return lambda: next(counter)


# -- stable ids --------------------------------------------------------------------------
def test_unchanged_clusters_keep_their_ids_whatever_the_labels():
    current = [3, 3, 7, 7, 7, 9]
    m = stable_ids(["a", "a", "b", "b", "b", "c"], current, new_id=ids_from(100))
    assert m.assign(["a", "a", "b", "b", "b", "c"]) == current
    assert m.aliases == {} and m.created == []
    assert m.diff["counts"]["unchanged"] == 3


def test_a_merge_keeps_the_older_id_even_when_the_newer_is_bigger():
    current = [5, 2, 5, 5, 5]  # 2 is older, 5 is bigger
    m = stable_ids([0, 0, 0, 0, 0], current, new_id=ids_from(100))
    assert m.ids[0] == 2
    assert m.aliases == {5: 2}
    assert m.diff["merged"] == {"2": [2, 5]}


def test_a_split_keeps_the_id_on_the_bigger_part_and_the_rest_is_new():
    current = [4, 4, 4, 4, 4]
    m = stable_ids(["x", "x", "x", "y", "y"], current, new_id=ids_from(100))
    assert m.assign(["x", "x", "x", "y", "y"]) == [4, 4, 4, 100, 100]
    assert m.created == [100] and m.aliases == {}
    assert m.diff["split"] == {"4": [4, 100]}


def test_max_overlap_wins_over_a_partial_older_id():
    # new cluster P: 3 of id 8 (all of it) + 1 of id 1 (id 1 has 2 more elsewhere)
    current = [8, 8, 8, 1, 1, 1]
    m = stable_ids(["P", "P", "P", "P", "Q", "Q"], current, new_id=ids_from(100))
    assert m.ids == {"P": 8, "Q": 1}


def test_ids_used_outside_the_reclustered_segments_are_not_aliased():
    m = stable_ids(["a", "a"], [1, 2], new_id=ids_from(100), still_used={2})
    assert m.ids["a"] == 1 and m.aliases == {}


def test_restoring_recorded_ids_revives_them_and_aliases_the_rest():
    m = restore_ids([3, 3, 4], [3, 3, 3])
    assert m.assign([3, 3, 4]) == [3, 3, 4]
    m = restore_ids([3, 4], [9, 9])
    assert m.aliases == {9: 3}


# -- graph -------------------------------------------------------------------------------
def edges(n, instance, pairs, h, v, f):
    return EdgeSet(n, np.array(instance).reshape(-1, 2), np.array(pairs).reshape(-1, 2),
                   np.array(h, float), np.array(v, float), np.array(f, float))  # fmt: skip


def test_graph_rebuild_under_thresholds():
    e = edges(5, [(0, 1)], [(1, 2), (3, 4)], [0.1, 0.3], [0.9, 0.9], [50, 50])
    inst, cls = rebuild(e, histogram=0.21, dimension_ratio=0.84, vfh=121)
    assert len(set(inst)) == 4 and inst[0] == inst[1]
    assert cls[0] == cls[1] == cls[2] and cls[3] != cls[4]
    _, cls = rebuild(e, histogram=0.35, dimension_ratio=0.84, vfh=121)
    assert cls[3] == cls[4]
    _, cls = rebuild(e, histogram=0.35, dimension_ratio=0.95, vfh=121)
    assert len(set(cls)) == 4  # V too strict: only the instance edge joins


def test_graph_rebuild_keeps_apart_pairs_whose_heights_disagreed():
    # as the worker: a pair of objects of other heights fails whatever H, V and F allow
    e = edges(4, [(0, 1)], [(0, 1), (2, 3)], [0.1, 0.1], [0.9, 0.9], [50, 50])
    e = EdgeSet(e.n, e.instance, e.class_pairs, e.histogram, e.dimension_ratio, e.vfh,
                np.array([True, False]))  # fmt: skip
    _, cls = rebuild(e, histogram=0.5, dimension_ratio=0.5, vfh=500)
    assert cls[0] == cls[1] and cls[2] != cls[3]
    assert e.restricted(np.array([False, False, True, True])).heights_agree.tolist() == [False]


def test_graph_rebuild_by_average_linkage_does_not_chain_classes():
    """Instances A = {0, 1}, B = {2}, C = {3, 4}: one passing pair A-B and one B-C, but the
    two pairs scored between A and C fail. Average linkage joins B to one of them and
    then compares the joined class with the other on all three pairs (one passes): apart.
    Connected components (the paper's) join all three."""
    e = edges(5, [(0, 1), (3, 4)], [(1, 2), (2, 3), (0, 4), (1, 3)],
              [0.1, 0.15, 0.5, 0.5], [0.9] * 4, [50] * 4)  # fmt: skip
    _, cls = rebuild(e, histogram=0.21, dimension_ratio=0.84, vfh=121, min_support=0.5)
    assert cls[0] == cls[1] == cls[2] and cls[3] == cls[4] and cls[0] != cls[3]
    _, single = rebuild(e, histogram=0.21, dimension_ratio=0.84, vfh=121)
    assert len(set(single)) == 1


# -- sweep -------------------------------------------------------------------------------
def constructed_sweep_data(seed=0):
    """3 classes x 3 objects x 4 segments; instance edges join each object's segments.
    Within a class, object 0-1 and 1-2 are joined by one class pair each, with histogram
    0.19 / 0.20, dimension ratio 0.95 / 0.90 and VFH 60 / 80: all three are needed for full
    inter-instance recall, so H >= 0.20, V <= 0.90, F >= 80. Wrong pairs (across classes)
    each fail one threshold just outside: histogram 0.30, ratio 0.70 or VFH 200. So the
    most conservative exact setting on the paper's grid is H = 0.20, V = 0.90, F = 81.
    Extra right pairs with looser scores (0.25, 0.85, 100) make looser settings exact too;
    the rule must still pick the most conservative one."""
    rng = np.random.default_rng(seed)
    seg_obj = np.repeat(np.arange(9), 4)
    seg_cls = seg_obj // 3
    instance = [(4 * o + k, 4 * o + k + 1) for o in range(9) for k in range(3)]
    pairs, h, v, f = [], [], [], []

    def add(a, b, hh, vv, ff):
        pairs.append((a, b)), h.append(hh), v.append(vv), f.append(ff)

    for c in range(3):
        o0, o1, o2 = 3 * c, 3 * c + 1, 3 * c + 2
        add(4 * o0, 4 * o1, 0.19, 0.95, 60.0)
        add(4 * o1 + 1, 4 * o2 + 2, 0.20, 0.90, 80.0)
    wrong = [(0, 12), (4, 24), (13, 30)]  # objects of different classes
    for (a, b), (hh, vv, ff) in zip(wrong, [(0.30, 0.95, 50.0), (0.10, 0.70, 50.0),
                                            (0.10, 0.95, 200.0)], strict=True):  # fmt: skip
        add(a, b, hh, vv, ff)
    for _ in range(10):  # right pairs (same class), with looser scores
        c, k = rng.integers(3), rng.integers(4)
        add(4 * (3 * c) + k, 4 * (3 * c + 2) + (3 - k), 0.25, 0.85, 100.0)
    e = edges(36, instance, pairs, h, v, f)
    labels = Labels(np.arange(36), seg_obj, seg_cls)
    return e, labels


def test_sweep_recovers_the_known_thresholds():
    e, labels = constructed_sweep_data()
    result = sweep(e, labels, grid_values(0.01, 0.55, 0.01), grid_values(0.5, 1.0, 0.01),
                   grid_values(1, 300, 10))  # fmt: skip
    assert result.settings == 55 * 51 * 30
    assert result.best(0.98) == (0.20, 0.90, 81.0)
    assert result.at(0.20, 0.90, 81.0) == (1.0, 1.0, 1.0)
    assert result.at(0.30, 0.90, 81.0)[0] < 0.98  # H too loose lets a wrong pair in
    assert result.at(0.20, 0.70, 81.0)[0] < 0.98  # V too loose
    assert result.at(0.20, 0.90, 201.0)[0] < 0.98  # F too loose
    assert result.at(0.19, 0.90, 81.0)[2] < 1.0  # H too strict misses a right pair


def test_sweep_metrics_match_a_full_rebuild_at_every_setting():
    from worker.clustering.metrics import association_score

    e, labels = constructed_sweep_data(seed=3)
    grid = (np.array([0.1, 0.25, 0.5]), np.array([0.6, 0.95]), np.array([50.0, 250.0]))
    result = sweep(e, labels, *grid)
    for i, j, k in itertools.product(range(3), range(2), range(2)):
        _, cls = rebuild(e, histogram=grid[0][i], dimension_ratio=grid[1][j], vfh=grid[2][k])
        s = association_score(cls[labels.index], labels.obj, labels.cls)
        assert result.precision[i, j, k] == pytest.approx(s.classwise_precision)
        assert result.intra_recall[i, j, k] == pytest.approx(s.intra_instance_recall)
        assert result.inter_recall[i, j, k] == pytest.approx(s.inter_instance_recall)


# -- DP tracker --------------------------------------------------------------------------
def planted(n_clusters=8, n_words=250, per_cluster=40, words_per_segment=40, seed=0):
    rng = np.random.default_rng(seed)
    phi = rng.dirichlet(np.full(n_words, 0.05), size=n_clusters)
    truth = np.repeat(np.arange(n_clusters), per_cluster)
    x = np.stack([rng.multinomial(words_per_segment, phi[t]) for t in truth])
    return x, truth


def test_gibbs_sampler_recovers_a_planted_mixture():
    x, truth = planted()
    dp = DPMultinomialMixture(alpha=9, theta=100, n_scans=60, rng=np.random.default_rng(7))
    dp.fit(x)
    assert adjusted_rand_score(truth, dp.labels_) >= 0.95
    assert dp.flips_ == 60 * len(x)


def test_gibbs_sampler_lets_other_threads_run():
    """The worker's heartbeat is a thread: a sampler holding the GIL for its whole run (the
    paper's 5000 scans take minutes) would let the job's lease expire."""
    x, _ = planted(n_clusters=10, per_cluster=100)
    DPMultinomialMixture(n_scans=2, rng=0).fit(x[:10])  # compile outside the measurement
    ticks, done = [], threading.Event()

    def ticker():
        while not done.is_set():
            ticks.append(time.perf_counter())
            time.sleep(0.002)

    fit = threading.Thread(target=lambda: DPMultinomialMixture(n_scans=400, rng=1).fit(x))
    t = threading.Thread(target=ticker)
    t.start()
    time.sleep(0.01)
    start = time.perf_counter()
    fit.start()
    fit.join()
    end = time.perf_counter()
    done.set()
    t.join()
    during = [k for k in ticks if start < k < end]
    assert end - start > 0.05  # long enough to tell
    assert len(during) >= 5, f"{len(during)} ticks in {end - start:.2f} s"


def test_gibbs_sampler_is_deterministic_for_a_seed():
    x, _ = planted(n_clusters=4, per_cluster=10)
    a = DPMultinomialMixture(n_scans=20, rng=3).fit(x).labels_
    b = DPMultinomialMixture(n_scans=20, rng=3).fit(x).labels_
    assert np.array_equal(a, b)


def _brute_force_conditional(x, z, m, alpha, theta, by_words):
    """p(z_m = c | z_-m, X) from full Dirichlet-multinomial marginal likelihoods (gammaln),
    not from the sampler's tables: prior weight x p(X | z with m in c) / p(X | z without m)."""
    w = x.shape[1]
    b = theta / w

    def log_marginal(rows):
        n = x[rows].sum(axis=0)
        return gammaln(w * b) - gammaln(w * b + n.sum()) + (gammaln(n + b) - gammaln(b)).sum()

    others = sorted({c for i, c in enumerate(z) if i != m})
    logs = []
    for c in others:
        members = [i for i in range(len(z)) if i != m and z[i] == c]
        weight = x[members].sum() if by_words else len(members)
        logs.append(np.log(weight) + log_marginal(members + [m]) - log_marginal(members))
    logs.append(np.log(alpha) + log_marginal([m]))
    p = np.exp(np.array(logs) - max(logs))
    return p / p.sum()


@pytest.mark.parametrize("prior_weight", ["words", "segments"])
def test_gibbs_conditionals_match_brute_force(prior_weight):
    rng = np.random.default_rng(1)
    x = rng.integers(0, 4, size=(6, 5))
    x[2] = [3, 0, 0, 1, 0]
    z = np.array([0, 0, 1, 1, 2, 0])
    dp = DPMultinomialMixture(alpha=2.0, theta=3.0, prior_weight=prior_weight)
    for m in range(6):
        got = dp.conditional(x, z, m)
        want = _brute_force_conditional(x, z, m, 2.0, 3.0, prior_weight == "words")
        np.testing.assert_allclose(got, want, rtol=1e-9)


def test_dp_rejects_bad_parameters():
    with pytest.raises(ValueError):
        DPMultinomialMixture(alpha=0)
    with pytest.raises(ValueError):
        DPMultinomialMixture(n_scans=10, burn_in=10)
    with pytest.raises(ValueError):
        DPMultinomialMixture(n_scans=2).fit(-np.ones((2, 2)))


# -- K-means baseline and visual words ---------------------------------------------------
def test_kmeans_tv_separates_separable_bags_given_k():
    x, truth = planted(n_clusters=4, per_cluster=15, words_per_segment=80, seed=2)
    labels = kmeans_tv(x, 4, rng=0)
    assert adjusted_rand_score(truth, labels) == 1.0
    with pytest.raises(ValueError):
        kmeans_tv(x, 0)


def test_visual_words_map_each_descriptor_to_its_nearest_centroid():
    rng = np.random.default_rng(0)
    prototypes = rng.integers(0, 256, size=(5, 32), dtype=np.uint8)
    noisy = []
    for p in prototypes:  # flip a few bits of each prototype
        d = np.repeat(p[None], 20, axis=0)
        flips = rng.integers(0, 8, size=(20, 32)) == 0
        noisy.append(
            np.bitwise_xor(d, (flips * rng.integers(1, 8, size=(20, 32))).astype(np.uint8))
        )
    vocab = learn_vocabulary(noisy, n_words=5, seed=0)
    assert vocab.size == 5
    words = [set(vocab.words(d).tolist()) for d in noisy]
    assert all(len(w) == 1 for w in words) and len(set().union(*words)) == 5
    bags = vocab.bags([noisy[0], np.zeros((0, 32), np.uint8)])
    assert bags.shape == (2, 5) and bags[0].sum() == 20 and bags[1].sum() == 0
    with pytest.raises(ValueError):
        learn_vocabulary([np.zeros((0, 32), np.uint8)])
