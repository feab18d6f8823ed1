"""Job ``recluster``: compute a new clustering version of a map's segments with a named
algorithm, store it (never touching the live graph), and activate it if asked.

Params: ``{clustering_id, map_id, algorithm, params, from, to, activate}``; the API creates
the clustering document (state ``queued``) before it queues the job.
"""

from __future__ import annotations

import io
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from models.clock import ts, utcnow
from models.clustering import ClusteringState
from service.queue.jobs import PermanentJobError
from service.queue.registry import JobContext
from service.store import Store
from service.store.clusterings import Assignment
from worker.clustering import graph as graph_algo
from worker.clustering.dp import DPMultinomialMixture
from worker.clustering.kmeans_tv import kmeans_tv
from worker.clustering.metrics import association_score, pairwise_score
from worker.clustering.stable_ids import stable_ids
from worker.clustering.words import Vocabulary, learn_vocabulary
from worker.jobs.cluster_data import MapSegments, load_edges, load_labels, load_orb, load_segments

Progress = Callable[[float, str], None]
Labelling = tuple[list[Any], list[Any], dict[str, Any]]


def _graph(store: Store, seg: MapSegments, params: dict[str, Any], progress: Progress) -> Labelling:
    settings = store.maps.settings(seg.map_id)
    h = params.get("histogram", settings.histogram_threshold)
    v = params.get("dimension_ratio", settings.dimension_ratio_threshold)
    f = params.get("vfh", settings.vfh_threshold)
    # the worker's class rule (the map's class_min_support) unless asked for another
    linkage = params.get("linkage")
    support = settings.class_min_support
    if linkage == "single":
        support = None
    elif linkage == "average":
        support = params.get("min_support") or support or 0.5
    progress(0.2, "loading edges")
    edges = load_edges(store, seg)
    progress(0.6, "average linkage" if support is not None else "components")
    inst, cls = graph_algo.rebuild(
        edges, histogram=h, dimension_ratio=v, vfh=f, min_support=support
    )
    info = {
        "thresholds": {"histogram": h, "dimension_ratio": v, "vfh": f, "min_support": support},
        "instance_edges": int(len(edges.instance)),
        "class_pairs": int(len(edges.class_pairs)),
        "class_edges_passing": int(graph_algo.passing(edges, h, v, f).sum()),
    }
    return [int(x) for x in inst], [int(x) for x in cls], info


def _words(
    store: Store, seg: MapSegments, params: dict[str, Any], progress: Progress
) -> tuple[Any, np.ndarray, dict[str, Any]]:
    """Bags of visual words of the segments (Mason 2012 Sec. VII), which of them have any,
    and what to report (the vocabulary is stored as an artifact)."""
    n_words, seed = int(params.get("words", 250)), int(params.get("seed", 0))
    progress(0.1, "loading ORB descriptors")
    per_segment = load_orb(store, seg.ids)
    progress(0.3, "learning visual words")
    vocabulary = learn_vocabulary([d for d in per_segment if len(d)], n_words, seed=seed)
    buf = io.BytesIO()
    np.save(buf, vocabulary.centroids)
    artifact = store.artifacts.put(
        "vocabulary",
        buf.getvalue(),
        map_id=seg.map_id,
        params={"words": vocabulary.size, "seed": seed},
        descriptors=int(sum(len(d) for d in per_segment)),
    )
    bags = Vocabulary(vocabulary.centroids).bags(per_segment)
    has_words = np.asarray(bags.sum(axis=1)).ravel() > 0
    info = {
        "vocabulary_artifact": artifact,
        "words": vocabulary.size,
        "segments_without_words": int((~has_words).sum()),
    }
    return bags, has_words, info


def _by_words(
    store: Store, seg: MapSegments, has_words: np.ndarray, labels: np.ndarray
) -> tuple[list[Any], list[Any]]:
    """Instances and classes from the word clusters of the segments that have words."""
    cls = _with_wordless(seg, has_words, labels)
    return _instances_within(seg, load_edges(store, seg), cls), cls


def _with_wordless(seg: MapSegments, has_words: np.ndarray, labels: np.ndarray) -> list[Any]:
    """Clusters of the segments that have words; a segment without visual words cannot be
    placed by them and keeps its current instance and class (Mason 2012 drops such
    segments; a live world model cannot)."""
    cls: list[Any] = []
    it = iter(labels)
    for k, ok in enumerate(has_words):
        cls.append(int(next(it)) if ok else f"c{seg.class_labels[k]}")
    return cls


def _instances_within(seg: MapSegments, edges: graph_algo.EdgeSet, cls: list[Any]) -> list[Any]:
    """Instances inside word clusters: components of the passed instance edges whose two
    segments are in the same cluster (an instance is one object at one place, Mason 2014)."""
    keep = [(a, b) for a, b in edges.instance if cls[a] == cls[b]]
    comp = graph_algo.components(len(seg.ids), np.array(keep, dtype=np.int64).reshape(-1, 2))
    return [int(x) for x in comp]


def _dp_words(
    store: Store, seg: MapSegments, params: dict[str, Any], progress: Progress
) -> Labelling:
    bags, has_words, info = _words(store, seg, params, progress)
    progress(0.4, f"Gibbs sampling ({params.get('n_scans', 5000)} scans)")
    dp = DPMultinomialMixture(
        alpha=params.get("alpha", 9.0),
        theta=params.get("theta", 100.0),
        n_scans=params.get("n_scans", 5000),
        burn_in=params.get("burn_in"),
        rng=int(params.get("seed", 0)),
        prior_weight=params.get("prior_weight", "words"),
    ).fit(bags[has_words])
    progress(0.9, "instances within clusters")
    inst, cls = _by_words(store, seg, has_words, dp.labels_)
    info.update(
        clusters=dp.n_clusters_,
        flips_per_second=round(dp.flips_per_second_),
        sampler_seconds=round(dp.seconds_, 2),
    )
    return inst, cls, info


def _kmeans_words(
    store: Store, seg: MapSegments, params: dict[str, Any], progress: Progress
) -> Labelling:
    bags, has_words, info = _words(store, seg, params, progress)
    k = min(int(params["k"]), int(has_words.sum()))
    progress(0.5, f"K-means (k={k}, total variation)")
    labels = kmeans_tv(bags[has_words].toarray(), k, rng=int(params.get("seed", 0)))
    inst, cls = _by_words(store, seg, has_words, labels)
    info.update(k=k)
    return inst, cls, info


ALGORITHMS: dict[str, Callable[[Store, MapSegments, dict[str, Any], Progress], Labelling]] = {
    "graph": _graph,
    "dp-words": _dp_words,
    "kmeans-words": _kmeans_words,
}


def quality(store: Store, seg: MapSegments, inst: list[Any], cls: list[Any]) -> dict[str, Any]:
    """Counts, and Mason 2014's scores against operator labels if there are any."""
    out: dict[str, Any] = {
        "segments": len(seg.ids),
        "instances": len(set(inst)),
        "classes": len(set(cls)),
    }
    labels, books = load_labels(store, seg)
    if len(labels.index):
        idx = labels.index
        score = association_score([cls[i] for i in idx], labels.obj.tolist(), labels.cls.tolist())
        out["labelled_segments"] = int(len(idx))
        out["classwise_precision"] = round(score.classwise_precision, 4)
        out["intra_instance_recall"] = round(score.intra_instance_recall, 4)
        out["inter_instance_recall"] = round(score.inter_instance_recall, 4)
        for level, predicted, truth in (
            ("instances", inst, labels.obj),
            ("classes", cls, labels.cls),
        ):
            pw = pairwise_score([predicted[i] for i in idx], truth.tolist())
            out[f"pairwise_{level}"] = {k: round(v, 4) for k, v in vars(pw).items()}
    return out


def preview_diff(seg: MapSegments, inst: list[Any], cls: list[Any]) -> dict[str, Any]:
    """What activating now would do to the current ids (placeholder ids for new ones)."""
    fresh = iter(range(-1, -(10**9), -1))
    return {
        "instances": stable_ids(inst, seg.instance, new_id=lambda: next(fresh)).diff,
        "classes": stable_ids(cls, seg.class_labels, new_id=lambda: next(fresh)).diff,
    }


def run(ctx: JobContext, params: dict[str, Any]) -> dict[str, Any]:
    store = ctx.store.current()
    cid = int(params["clustering_id"])
    doc = store.clusterings.get(cid)
    if doc is None:
        raise PermanentJobError(f"clustering {cid} not found")
    algorithm = doc.algorithm
    if algorithm not in ALGORITHMS:
        raise PermanentJobError(f"unknown algorithm {algorithm!r}")
    store.clusterings.update(cid, state=ClusteringState.COMPUTING.value, job_id=ctx.job.id)
    started = time.perf_counter()
    window = doc.input
    seg = load_segments(store, doc.map_id, window.get("from"), window.get("to"))
    if not seg.ids:
        raise PermanentJobError(f"map {doc.map_id!r} has no segments in the window")

    def progress(fraction: float, stage: str) -> None:
        ctx.progress(min(0.05 + 0.85 * fraction, 0.9), stage)

    inst, cls, info = ALGORITHMS[algorithm](store, seg, dict(doc.params), progress)
    ctx.progress(0.92, "scoring")
    metrics = {**quality(store, seg, inst, cls), **info,
               "seconds": round(time.perf_counter() - started, 2)}  # fmt: skip
    store.clusterings.save_assignment(cid, Assignment(seg.ids, inst, cls), field="assignment_blob")
    store.clusterings.update(
        cid,
        state=ClusteringState.READY.value,
        label_kind="labels",
        metrics=metrics,
        diff=preview_diff(seg, inst, cls),
        computed_at=ts(utcnow()),
        input={**window, "segments": len(seg.ids)},
    )
    result: dict[str, Any] = {"clustering_id": cid, "metrics": metrics}
    if params.get("activate"):
        from worker.jobs.activate import activate

        ctx.progress(0.95, "activating")
        result["activation"] = activate(store, cid, owner=f"{ctx.job.id}:{ctx.job.attempts}")
    ctx.progress(1.0, "done")
    return result


def on_dead(store: Store, job: Any) -> None:
    cid = job.params.get("clustering_id")
    if cid is not None:
        store.clusterings.update(
            int(cid), state=ClusteringState.FAILED.value, error=job.error or "failed"
        )
