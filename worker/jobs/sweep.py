"""Job ``sweep``: choose the class thresholds (H, V, F) of a map from operator labels, as
Mason 2014 Sec. VII-A does, over the pair scores cached in ``edges`` (no descriptor or ICP
work). The result is a parameter set version; activating it sets the map's thresholds and
runs a ``graph`` recluster.

Time-ordered fifths (the paper's Fig. 6): the labelled segments are sorted by time and cut
into five groups; the sweep trains on group 1, then 1-2, ..., 1-5 (the graph of each
training set holds only the segments up to its last labelled time) and each choice is
evaluated on the entire data set. The chosen parameter set is the one trained on all five.

Params: ``{parameter_set_id, map_id, histogram_step, dimension_ratio_step, vfh_step,
min_precision, fifths}``.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from models.clock import ts, utcnow
from service.queue.jobs import PermanentJobError
from service.queue.registry import JobContext
from service.store import Store
from worker.clustering.sweep import MIN_PRECISION, PAPER_GRID, Labels, SweepResult, grid_values
from worker.clustering.sweep import sweep as run_sweep
from worker.jobs.cluster_data import load_edges, load_labels, load_segments

FIFTHS = 5
#: The paper's Willow Garage choice, reported next to the sweep's for comparison.
PAPER_DEFAULT = (0.21, 0.84, 121.0)


def _scores(result: SweepResult, h: float, v: float, f: float) -> dict[str, float]:
    p, intra, inter = result.at(h, v, f)
    return {
        "classwise_precision": round(p, 4),
        "intra_instance_recall": round(intra, 4),
        "inter_instance_recall": round(inter, 4),
    }


def sweep_map(
    store: Store, map_id: str, params: dict[str, Any], progress: Any = None
) -> dict[str, Any]:
    """The sweep's findings for a map (pure computation over stored scores)."""
    started = time.perf_counter()
    seg = load_segments(store, map_id)
    edges = load_edges(store, seg)
    labels, books = load_labels(store, seg)
    if not len(labels.index):
        raise PermanentJobError(f"map {map_id!r} has no labelled segments (POST /v1/labels)")
    load_s = time.perf_counter() - started
    grids = {
        name: grid_values(lo, hi, float(params.get(f"{name}_step", step)))
        for name, (lo, hi, step) in PAPER_GRID.items()
    }
    floor = float(params.get("min_precision", MIN_PRECISION))
    full = run_sweep(edges, labels, grids["histogram"], grids["dimension_ratio"], grids["vfh"])
    if progress:
        progress(0.3, "swept all data")
    fifths = []
    if params.get("fifths", True):
        stamps = seg.stamps[labels.index]
        order = np.argsort(stamps, kind="stable")
        for k in range(1, FIFTHS + 1):
            last = stamps[order[int(np.ceil(k * len(order) / FIFTHS)) - 1]]
            keep = seg.stamps <= last
            idx = np.cumsum(keep) - 1
            in_train = keep[labels.index]
            train_labels = Labels(
                idx[labels.index[in_train]], labels.obj[in_train], labels.cls[in_train]
            )
            train = run_sweep(
                edges.restricted(keep),
                train_labels,
                grids["histogram"],
                grids["dimension_ratio"],
                grids["vfh"],
            )
            choice = train.best(floor)
            row: dict[str, Any] = {"train_fifths": k, "labelled": int(in_train.sum())}
            if choice is not None:
                row["params"] = dict(
                    zip(("histogram", "dimension_ratio", "vfh"), choice, strict=True)
                )
                row["train"] = _scores(train, *choice)
                row["entire"] = _scores(full, *choice)
            fifths.append(row)
            if progress:
                progress(0.3 + 0.6 * k / FIFTHS, f"trained on {k}/5")
    choice = full.best(floor)
    seconds = time.perf_counter() - started
    passes = len(grids["dimension_ratio"]) * len(grids["vfh"]) * (1 + len(fifths))
    out: dict[str, Any] = {
        "labelled_segments": int(len(labels.index)),
        "objects": len(books["objects"]),
        "classes": len(books["classes"]),
        "segments": len(seg.ids),
        "class_pairs": int(len(edges.class_pairs)),
        "instance_edges": int(len(edges.instance)),
        "grid": {name: [float(g[0]), float(g[-1]), len(g)] for name, g in grids.items()},
        "settings_per_sweep": full.settings,
        "graph_passes": passes,
        "min_precision": floor,
        "fifths": fifths,
        "paper_default": {
            "params": dict(
                zip(("histogram", "dimension_ratio", "vfh"), PAPER_DEFAULT, strict=True)
            ),
            **_scores(full, *PAPER_DEFAULT),
        },
        "seconds": round(seconds, 2),
        "load_seconds": round(load_s, 2),
    }
    if choice is not None:
        out["chosen"] = dict(zip(("histogram", "dimension_ratio", "vfh"), choice, strict=True))
        out["chosen_scores"] = _scores(full, *choice)
    return out


def run(ctx: JobContext, params: dict[str, Any]) -> dict[str, Any]:
    store = ctx.store.current()
    pid = int(params["parameter_set_id"])
    doc = store.parameter_sets.get(pid)
    if doc is None:
        raise PermanentJobError(f"parameter set {pid} not found")
    store.parameter_sets.update(pid, state="computing", job_id=ctx.job.id)
    found = sweep_map(store, doc.map_id, dict(doc.request), ctx.progress)
    chosen = found.get("chosen")
    store.parameter_sets.update(
        pid,
        state="ready" if chosen else "no_solution",
        metrics=found,
        computed_at=ts(utcnow()),
        **(chosen or {}),
    )
    ctx.progress(1.0, "done")
    return {"parameter_set_id": pid, "chosen": chosen, "seconds": found["seconds"]}


def on_dead(store: Store, job: Any) -> None:
    pid = job.params.get("parameter_set_id")
    if pid is not None:
        store.parameter_sets.update(int(pid), state="failed", error=job.error or "failed")
