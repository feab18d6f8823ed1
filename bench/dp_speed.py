"""``python -m bench.dp_speed`` (in ``make bench-recluster``): Gibbs sampler speed (flips
per second, one core) on 2,000 segments x 250 visual words, the size the issue names, and
recovery of the planted mixture.

Bags of words are drawn from a planted mixture (20 objects, sparse word distributions,
60 words per segment, fixed seed). The numba kernel is compiled before timing. Median of
several runs.
"""

from __future__ import annotations

import argparse
import statistics

import numpy as np
from sklearn.metrics import adjusted_rand_score

from worker.clustering.dp import DPMultinomialMixture


def planted(segments: int, words: int, objects: int, per_segment: int, seed: int):
    rng = np.random.default_rng(seed)
    phi = rng.dirichlet(np.full(words, 0.05), size=objects)
    truth = rng.integers(0, objects, segments)
    return np.stack([rng.multinomial(per_segment, phi[t]) for t in truth]), truth


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--segments", type=int, default=2000)
    parser.add_argument("--words", type=int, default=250)
    parser.add_argument("--objects", type=int, default=20)
    parser.add_argument("--per-segment", type=int, default=60)
    parser.add_argument("--scans", type=int, default=200)
    parser.add_argument("--runs", type=int, default=5)
    args = parser.parse_args()
    x, truth = planted(args.segments, args.words, args.objects, args.per_segment, seed=0)
    DPMultinomialMixture(n_scans=2, rng=0).fit(x[:20])  # compile
    rates, aris, ks = [], [], []
    for run in range(args.runs):
        dp = DPMultinomialMixture(alpha=9, theta=100, n_scans=args.scans, rng=run).fit(x)
        rates.append(dp.flips_per_second_)
        aris.append(adjusted_rand_score(truth, dp.labels_))
        ks.append(dp.n_clusters_)
    print(f"DP tracker, {args.segments} segments x {args.words} words ({args.objects} planted "
          f"objects, {args.per_segment} words each), {args.scans} scans, "
          f"{args.runs} runs:")  # fmt: skip
    print(f"  flips/s median {statistics.median(rates):,.0f} (min {min(rates):,.0f}, "
          f"max {max(rates):,.0f})")  # fmt: skip
    print(f"  ARI vs planted median {statistics.median(aris):.3f}, clusters {sorted(ks)}")


if __name__ == "__main__":
    main()
