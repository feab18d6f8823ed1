"""``objectworld bench recluster WORLD`` (``make bench-recluster``): batch reclustering on a
simulated world, through the HTTP API.

1. Patrol the world and let the incremental pipeline discover objects (as ``bench
   discovery`` does).
2. Label every segment that shows one object with its true object and class
   (``POST /v1/labels``: the simulator plays the operator).
3. Sweep H, V, F at the paper's resolution (``POST /v1/maps/{map}/sweep``) and time it.
4. Compute clustering versions: ``graph`` at the paper's defaults and at the sweep's choice,
   ``dp-words`` (alpha 9, theta 100, 5000 scans, W 250) and ``kmeans-words`` with the true
   number of classes; read their scores against the labels.
5. Print the quality table next to the incremental graph's.
"""

from __future__ import annotations

import time
from typing import Any

from api.client import Client
from bench.discovery import LabelledSegment
from bench.discovery import run as run_discovery
from bench.metrics import association_score, pairwise_score

PAPER_GRAPH = {"histogram": 0.21, "dimension_ratio": 0.84, "vfh": 121.0}


def _wait(admin: Client, job_id: str) -> float:
    start = time.monotonic()
    job = admin.wait_for_job(job_id, timeout_s=7200)
    if job.state.value != "done":
        raise RuntimeError(f"job {job_id} {job.state.value}: {job.error}")
    return time.monotonic() - start


def _clustering(
    admin: Client, map_id: str, algorithm: str, params: dict[str, Any]
) -> dict[str, Any]:
    accepted = admin.recluster(map_id, algorithm, params)
    wall = _wait(admin, accepted.job_id)
    c = admin.get_clustering(accepted.clustering_id)
    return {"clustering_id": c.clustering_id, "algorithm": algorithm, "params": params,
            "wall_s": round(wall, 1), **c.metrics}  # fmt: skip


def _incremental(labelled: list[LabelledSegment]) -> dict[str, Any]:
    """The live graph's scores; cluster counts over all segments, as for the versions."""
    good = [s for s in labelled if s.object_id is not None]
    inst = [s.segment.instance_id for s in good]
    cls = [s.segment.class_id for s in good]
    gi, gc = [s.gt_instance for s in good], [s.gt_class for s in good]
    a = association_score(cls, gi, gc)
    return {
        "algorithm": "incremental",
        "instances": len({s.segment.instance_id for s in labelled}),
        "classes": len({s.segment.class_id for s in labelled}),
        "classwise_precision": a.classwise_precision,
        "intra_instance_recall": a.intra_instance_recall,
        "inter_instance_recall": a.inter_instance_recall,
        "pairwise_instances": vars(pairwise_score(inst, gi)),
        "pairwise_classes": vars(pairwise_score(cls, gc)),
    }


def batch(
    admin: Client, map_id: str, labelled: list[LabelledSegment], *, n_scans: int
) -> dict[str, Any]:
    good = [s for s in labelled if s.object_id is not None]
    rows = [{"segment_id": s.segment.segment_id, "object": f"object-{s.gt_instance}",
             "class": f"class-{s.gt_class}"} for s in good]  # fmt: skip
    for k in range(0, len(rows), 5000):
        admin.post_labels(rows[k : k + 5000])
    out: dict[str, Any] = {"labelled_segments": len(rows), "rows": [_incremental(labelled)]}
    accepted = admin.sweep(map_id)
    wall = _wait(admin, accepted.job_id)
    ps = admin.get_parameter_set(accepted.parameter_set_id)
    out["sweep"] = {"wall_s": round(wall, 2), "state": ps.state, **ps.metrics}
    out["rows"].append(_clustering(admin, map_id, "graph", PAPER_GRAPH))
    if ps.histogram is not None:
        chosen = {"histogram": ps.histogram, "dimension_ratio": ps.dimension_ratio, "vfh": ps.vfh}
        out["rows"].append(_clustering(admin, map_id, "graph", chosen))
    out["rows"].append(_clustering(admin, map_id, "dp-words", {"n_scans": n_scans}))
    true_classes = len({s.gt_class for s in good})
    out["rows"].append(_clustering(admin, map_id, "kmeans-words", {"k": true_classes}))
    out["true"] = {"instances": len({s.gt_instance for s in good}), "classes": true_classes}
    return out


def run(
    world: str, *, workers: int = 2, n_scans: int = 5000, show_progress: bool = True
) -> dict[str, Any]:
    return run_discovery(world, workers=workers, show_progress=show_progress,
                         then=lambda admin, map_id, labelled: batch(admin, map_id, labelled,
                                                                     n_scans=n_scans))  # fmt: skip


def _name(row: dict[str, Any]) -> str:
    p = row.get("params") or {}
    if row["algorithm"] == "graph":
        return f"graph H={p['histogram']:.2f} V={p['dimension_ratio']:.2f} F={p['vfh']:.0f}"
    if row["algorithm"] == "dp-words":
        return f"dp-words ({p.get('n_scans', 5000)} scans)"
    if row["algorithm"] == "kmeans-words":
        return f"kmeans-words (k={p['k']})"
    return "incremental graph (live)"


def format_table(r: dict[str, Any]) -> str:
    b = r["then"]
    lines = [
        f"{r['world']}: {r['frames']} frames, {b['labelled_segments']} labelled segments, "
        f"{b['true']['instances']} true instances in {b['true']['classes']} classes",
        "",
        f"{'clustering':<34} {'inst':>5} {'cls':>5} | {'P':>6} {'intra':>6} {'inter':>6} | "
        f"{'inst P/R/F':>17} {'ARI':>5} | {'class P/R/F':>17} {'ARI':>5}",
    ]
    for row in b["rows"]:
        pi, pc = row["pairwise_instances"], row["pairwise_classes"]
        lines.append(
            f"{_name(row):<34} {row['instances']:>5} {row['classes']:>5} | "
            f"{row['classwise_precision']:>6.3f} {row['intra_instance_recall']:>6.3f} "
            f"{row['inter_instance_recall']:>6.3f} | "
            f"{pi['precision']:.3f}/{pi['recall']:.3f}/{pi['f1']:.3f} {pi['ari']:>5.3f} | "
            f"{pc['precision']:.3f}/{pc['recall']:.3f}/{pc['f1']:.3f} {pc['ari']:>5.3f}"
        )
    s = b["sweep"]
    lines += ["", f"sweep ({s['settings_per_sweep']} settings x {1 + len(s['fifths'])} training "
              f"sets, {s['graph_passes']} union-find passes over {s['class_pairs']} scored "
              f"pairs): {s['seconds']:.2f} s in the job ({s['load_seconds']:.2f} s loading), "
              f"{s['wall_s']:.2f} s wall"]  # fmt: skip
    for f in s["fifths"]:
        if "params" in f:
            p, e = f["params"], f["entire"]
            lines.append(
                f"  trained on {f['train_fifths']}/5 ({f['labelled']} labelled): "
                f"H={p['histogram']:.2f} V={p['dimension_ratio']:.2f} F={p['vfh']:.0f} "
                "-> entire data P "
                f"{e['classwise_precision']:.3f} intra {e['intra_instance_recall']:.3f} "
                f"inter {e['inter_instance_recall']:.3f}"
            )
        else:
            lines.append(
                f"  trained on {f['train_fifths']}/5: no setting reaches the precision floor"
            )
    dp = next((row for row in b["rows"] if row["algorithm"] == "dp-words"), None)
    if dp:
        lines.append(f"dp-words sampler: {dp['flips_per_second']:,} flips/s, "
                     f"{dp['sampler_seconds']} s; {dp['segments_without_words']} segments "
                     "without ORB words keep their incremental class")  # fmt: skip
    return "\n".join(lines)
