"""``objectworld bench discovery --generated N --seed S``: the discovery benchmark on N worlds
drawn at random (``sim.generate``, seeds S, S+1, ...), a row a world and their minimum and
mean: figures on worlds no threshold was chosen on."""

from __future__ import annotations

import statistics
import tempfile
from pathlib import Path
from typing import Any

from bench.discovery import run
from sim.generate import generate_world, to_toml

#: (label, path into a result of ``bench.discovery.run``)
COLUMNS = [
    ("seg P", ("segmentation", "precision")),
    ("seg R", ("segmentation", "recall")),
    ("classwise P", ("association", "classwise_precision")),
    ("intra R", ("association", "intra_instance_recall")),
    ("inter R", ("association", "inter_instance_recall")),
    ("changes P", ("changes", "object_changed_precision")),
    ("changes R", ("changes", "object_changed_recall")),
    ("R in sight", ("changes", "object_changed_recall_observable")),
]


def _get(result: dict[str, Any], path: tuple[str, ...]) -> float:
    value: Any = result
    for key in path:
        value = value[key]
    return float(value)


def run_generated(count: int, seed: int, **kwargs: Any) -> dict[str, Any]:
    """``bench.discovery.run`` on ``count`` generated worlds; ``kwargs`` as for it."""
    rows: list[dict[str, Any]] = []
    with tempfile.TemporaryDirectory(prefix="objectworld-worlds-") as tmp:
        for s in range(seed, seed + count):
            path = Path(tmp) / f"generated-{s}.toml"
            path.write_text(to_toml(generate_world(s)))
            result = run(str(path), **kwargs)
            rows.append({"seed": s, "result": result,
                         **{label: _get(result, key) for label, key in COLUMNS}})  # fmt: skip
    values = {label: [float(r[label]) for r in rows] for label, _ in COLUMNS}
    summary = {
        "min": {label: min(v) for label, v in values.items()},
        "mean": {label: statistics.fmean(v) for label, v in values.items()},
    }
    return {"worlds": rows, **summary}


def format_generated(r: dict[str, Any]) -> str:
    head = f"  {'world':>14s} " + " ".join(f"{label:>11s}" for label, _ in COLUMNS)
    lines = ["discovery on generated worlds", head]
    for row in r["worlds"]:
        counts = row["result"]["counts"]
        found = (f"   classes {counts['found_classes']} found / {counts['true_classes']}, "
                 f"instances {counts['found_instances']} / {counts['true_instances']}")
        lines.append(f"  {'generated-' + str(row['seed']):>14s} "
                     + " ".join(f"{row[label]:11.3f}" for label, _ in COLUMNS) + found)
    for which in ("min", "mean"):
        lines.append(f"  {which:>14s} " + " ".join(f"{r[which][label]:11.3f}"
                                                   for label, _ in COLUMNS))  # fmt: skip
    return "\n".join(lines)
