"""``objectworld bench segmentation mosd DIR [DIR ...]``: labelled real tabletop scenes, each
POSTed as its own map through the HTTP API, segmented by the service's worker, read back and
scored with the 50-50 rule one to one (Mason 2012), per set and, within a set, for the scenes
with at most and more than ``CLUTTER_OBJECTS`` objects. ``--baseline`` scores the naive
Open3D segmenter (``bench.naive_segmenter``) on the same scenes; ``--explain`` says where
each missed object was lost (``bench.segmentation_explain``), ``--crops DIR`` draws them."""

from __future__ import annotations

import time
from collections import Counter
from pathlib import Path
from typing import Any, cast

from tqdm import tqdm

from api.client import ApiError, Client
from bench.metrics import Box, segmentation_score
from bench.naive_segmenter import naive_segments
from bench.realdata import service
from bench.segmentation_explain import (
    CAUSES,
    cause_table,
    explain_scene,
    segment_scene,
    write_crops,
)
from sim.importer import LabelledScene, read_mosd

#: Scenes with more objects than this are "cluttered" (mosd-learn has one, mosd-test-even
#: about a third of its scenes).
CLUTTER_OBJECTS = 4

# What a true object is (``LabelledScene.object_masks``): the headline counts each visible
# object once; "parts" scores against every label, "whole" joins the pieces of an object on
# both sides of an occluder.
TRUTHS = {
    "objects": "visible objects (touching parts of one object joined)",
    "parts": "labelled parts (each label its own object)",
    "whole": "whole objects (also pieces apart behind an occluder joined)",
}
GROUPS = {"all": "all scenes", "le4": f"<= {CLUTTER_OBJECTS} objects",
          "gt4": f"> {CLUTTER_OBJECTS} objects"}  # fmt: skip


def _boxes(masks: dict[int, Any]) -> list[Box]:
    out: list[Box] = []
    for mask in masks.values():
        v, u = mask.nonzero()
        out.append((int(u.min()), int(v.min()), int(u.max()) + 1, int(v.max()) + 1))
    return out


def _score(pairs: list[tuple[list[Box], list[Box]]]) -> dict[str, Any]:
    s = segmentation_score(pairs)
    return {"segments": s.predicted, "objects": s.objects, "correct": s.correct,
            "precision": s.precision, "recall": s.recall}  # fmt: skip


def _grouped(pairs: list[tuple[list[Box], list[Box]]], counts: list[int]) -> dict[str, Any]:
    """The score over all scenes and over the scenes with <= / > CLUTTER_OBJECTS objects."""
    return {
        "all": _score(pairs),
        "le4": _score([p for p, n in zip(pairs, counts, strict=True) if n <= CLUTTER_OBJECTS]),
        "gt4": _score([p for p, n in zip(pairs, counts, strict=True) if n > CLUTTER_OBJECTS]),
    }


def _post_set(
    scenes: list[LabelledScene], robot: Client, run_id: int, name: str, show_progress: bool
) -> tuple[dict[str, Any], dict[str, str]]:
    """POST each scene as its own map; (accepted frame per scene, rejection per scene)."""
    accepted, rejected = {}, {}
    for scene in tqdm(scenes, desc=f"post {name}", unit="scene", disable=not show_progress):
        key = f"mosd-{run_id}-{name}-{scene.name}"
        meta = {"robot_id": "mosd", "map_id": key, "frame_id": key,
                "stamp": 1_700_000_000.0, **scene.meta}  # fmt: skip
        try:
            accepted[scene.name] = robot.post_frame(meta, scene.color, scene.depth)
        except ApiError as exc:  # counted as missed; the benchmark goes on
            rejected[scene.name] = str(exc)
    return accepted, rejected


def run_set(
    directory: Path,
    admin: Client,
    robot: Client,
    *,
    run_id: int,
    baseline: bool = False,
    explain: bool = False,
    crops: Path | None = None,
    show_progress: bool = True,
) -> dict[str, Any]:
    """One labelled set through a running service; see the module docstring."""
    scenes = list(read_mosd(directory))
    name = Path(directory).name
    accepted, rejected = _post_set(scenes, robot, run_id, name, show_progress)
    jobs = admin.wait_for_jobs([a.job_id for a in accepted.values() if a.job_id], timeout_s=1800)
    failed = {s for s, j in zip(accepted, jobs, strict=True) if j.state.value != "done"}
    truths: dict[str, list[list[Box]]] = {k: [] for k in TRUTHS}
    ours: list[list[Box]] = []
    rows = []
    for scene in scenes:
        a = accepted.get(scene.name)
        predicted: list[Box] = []
        if a and scene.name not in failed:
            predicted = [tuple(s.pixel_box) for s in admin.get_frame_segments(a.frame_id)]
        objects = _boxes(scene.object_masks())
        truths["objects"].append(objects)
        truths["parts"].append(_boxes(scene.part_masks()))
        truths["whole"].append(_boxes(scene.object_masks(join_hidden=True)))
        ours.append(predicted)
        one = segmentation_score([(predicted, objects)])
        rows.append({"scene": scene.name, "objects": len(objects), "segments": len(predicted),
                     "found": one.found,
                     "state": "rejected" if scene.name in rejected else
                     "failed" if scene.name in failed else "done"})  # fmt: skip
    counts = [len(t) for t in truths["objects"]]
    result: dict[str, Any] = {
        "set": name,
        "scenes": len(scenes),
        "rejected": rejected,
        "failed": sorted(failed),
        "ours": _grouped(list(zip(ours, truths["objects"], strict=True)), counts),
        "against": {k: _score(list(zip(ours, t, strict=True))) for k, t in truths.items()},
        "per_scene": rows,
    }
    if baseline:
        naive = [
                 cast(list[Box], naive_segments(s.depth, s.meta["intrinsics"],
                                                float(s.meta["depth_scale"])))
                 for s in tqdm(scenes, desc=f"baseline {name}", unit="scene",
                               disable=not show_progress)]  # fmt: skip
        result["baseline"] = _grouped(list(zip(naive, truths["objects"], strict=True)), counts)
        for row, boxes in zip(rows, naive, strict=True):
            row["baseline_segments"] = len(boxes)
    if explain:
        result.update(_explain(scenes, ours, crops, show_progress))
    return result


def _explain(scenes: list[LabelledScene], ours: list[list[Box]], crops: Path | None,
             show_progress: bool) -> dict[str, Any]:  # fmt: skip
    """Causes of the missed objects, from the worker's pipeline run again in-process with a
    trace; scenes where that run's segments differ from the service's are counted."""
    misses, differ = [], []
    for scene, served in tqdm(list(zip(scenes, ours, strict=True)), desc="explain",
                              unit="scene", disable=not show_progress):  # fmt: skip
        run = segment_scene(scene)
        if sorted(run.boxes) != sorted(served):
            differ.append(scene.name)
        found = explain_scene(scene, run)
        misses += found
        if crops is not None and found:
            write_crops(scene, run, found, crops)
    on_object = Counter(m.cause for m in misses if m.on_object)
    return {
        "causes": cause_table(misses),
        "causes_on_object": {c: on_object.get(c, 0) for c in CAUSES},
        "misses": [{"scene": m.scene, "label": m.label, "cause": m.cause, "detail": m.detail,
                    "on_object": m.on_object} for m in misses],  # fmt: skip
        "explained_differently": differ,
    }


def run_mosd(
    directories: list[Path],
    *,
    url: str | None = None,
    api_key: str | None = None,
    workers: int = 2,
    baseline: bool = False,
    explain: bool = False,
    crops: Path | None = None,
    show_progress: bool = True,
) -> dict[str, Any]:
    """Every set through one service (started here unless ``url``)."""
    with service(url, api_key, workers) as (base, admin_key), Client(base, admin_key) as admin:
        robot = Client(base, admin.create_key("robot", name="bench-mosd").api_key)
        run_id = int(time.time())
        try:
            sets = [
                run_set(Path(d), admin, robot, run_id=run_id, baseline=baseline,
                        explain=explain, crops=Path(crops) / Path(d).name if crops else None,
                        show_progress=show_progress)  # fmt: skip
                for d in directories
            ]
        finally:
            robot.close()
    return {"sets": sets}


def _pr(s: dict[str, Any]) -> str:
    return f"{s['precision']:.3f} / {s['recall']:.3f}" if s["objects"] else "  -   /   -  "


def format_mosd(r: dict[str, Any], verbose: bool = False) -> str:
    lines = ["segmentation benchmark (mOSD), 50-50 rule one to one, precision / recall"]
    head = f"  {'set':18s} {'scenes':>22s} {'objects':>7s} {'segments':>8s}  {'objectworld':^15s}"
    if any("baseline" in s for s in r["sets"]):
        head += f"  {'naive Open3D':^15s}"
    lines.append(head)
    for s in r["sets"]:
        for key, what in GROUPS.items():
            ours = s["ours"][key]
            scenes = sum(1 for row in s["per_scene"] if key == "all" or (
                (row["objects"] <= CLUTTER_OBJECTS) == (key == "le4")))  # fmt: skip
            line = (f"  {s['set'] if key == 'all' else '':18s} {what + ' ' + str(scenes):>22s} "
                    f"{ours['objects']:7d} {ours['segments']:8d}  {_pr(ours):^15s}")  # fmt: skip
            if "baseline" in s:
                line += f"  {_pr(s['baseline'][key]):^15s}"
            lines.append(line)
        for key, what in TRUTHS.items():
            t = s["against"][key]
            lines.append(f"  {'':18s} against {what}: {t['objects']} objects, {_pr(t)}")
        if s["rejected"] or s["failed"]:
            lines.append(f"  {'':18s} rejected {len(s['rejected'])} scenes, failed "
                         f"{len(s['failed'])} (their objects count as missed): "
                         + ", ".join([*s["rejected"], *s["failed"]]))  # fmt: skip
        if "causes" in s:
            missed = sum(s["causes"].values())
            causes = ", ".join(f"{c} {n} ({s['causes_on_object'][c]} on an object)"
                               for c, n in s["causes"].items() if n)  # fmt: skip
            lines.append(f"  {'':18s} missed {missed}: {causes or 'none'}")
            if s["explained_differently"]:
                lines.append(f"  {'':18s} (in-process segments differ from the service's in "
                             f"{len(s['explained_differently'])} scenes)")  # fmt: skip
            if verbose:
                for m in s["misses"]:
                    lines.append(f"    {m['scene']:8s} {m['label']:4d} {m['cause']:8s} "
                                 f"{m['detail']}")  # fmt: skip
        if verbose:
            lines.append(f"    {'scene':10s} {'objects':>7s} {'segments':>8s} {'found':>5s}")
            for row in s["per_scene"]:
                naive = row.get("baseline_segments")
                extra = f" baseline {naive}" if naive is not None else ""
                lines.append(f"    {row['scene']:10s} {row['objects']:7d} {row['segments']:8d} "
                             f"{row['found']:5d} {row['state']}{extra}")  # fmt: skip
    return "\n".join(lines)
