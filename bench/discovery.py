"""``objectworld bench discovery WORLD``: patrol a simulated world through the HTTP API, let
the service discover objects, read back what it found through the public query API, and
score it against the ground truth with the papers' metrics."""

from __future__ import annotations

import math
import statistics
import time
from collections import Counter, defaultdict, deque
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from datetime import UTC, datetime
from typing import Any

import numpy as np
from tqdm import tqdm

from api.client import Client
from bench.change_causes import change_causes
from bench.metrics import (
    association_score,
    change_score,
    pairwise_score,
    segmentation_score,
)
from bench.runner import RunningService, cpu_s, peak_rss_mb, running_service
from models.frames import FrameAccepted
from models.world import FeatureEventPublic, MapSettings, SegmentPublic
from service.images import decode_color
from sim.patrol import plan_views, session_start
from sim.robot import FrameTruth, Upload, frame_truth, patrol, post_upload, render_uploads
from sim.scenario import Scenario, build_scenario
from sim.world import CameraSpec, World, load_world
from worker.clustering.dp import DPMultinomialMixture
from worker.clustering.kmeans_tv import kmeans_tv
from worker.clustering.words import learn_vocabulary
from worker.descriptors import orb_features, rle_to_mask

#: Objects smaller than this in a frame (pixels at 640x480, scaled) are not expected to be
#: segmented; nor are objects farther than the segmentation range.
MIN_VISIBLE_PX = 300
MAX_OBJECT_DEPTH_M = 4.0
#: A segment belongs to the object covering most of its pixels if that is at least half.
LABEL_MAJORITY = 0.5


@dataclass
class LabelledSegment:
    segment: SegmentPublic
    object_id: int | None  # None: a non-object or an undersegmentation ("bad" segment)
    gt_instance: int | None
    gt_class: int | None


def label_segments(
    truth: FrameTruth,
    segments: list[SegmentPublic],
    placements: dict[int, Any],
    class_of: dict[int, int],
) -> list[LabelledSegment]:
    h, w = truth.object_ids.shape
    out = []
    for seg in segments:
        mask = rle_to_mask(seg.mask.model_dump(), w, h)
        values = truth.object_ids[mask]
        if values.size == 0:
            continue
        obj, count = Counter(values.tolist()).most_common(1)[0]
        if obj == 0 or count < LABEL_MAJORITY * values.size or obj not in placements:
            out.append(LabelledSegment(seg, None, None, None))
        else:
            out.append(LabelledSegment(seg, obj, placements[obj].instance_id, class_of[obj]))
    return out


@contextmanager
def _service(
    url: str | None,
    api_key: str | None,
    workers: int,
    worker_jobs: int | None = None,
    worker_cores: set[int] | None = None,
) -> Iterator[tuple[str, str, RunningService | None]]:
    if url:
        if not api_key:
            raise SystemExit("--url needs --api-key (an admin key)")
        if worker_cores:
            raise SystemExit("--worker-cores pins the workers of a service the benchmark starts")
        yield url, api_key, None
        return
    with running_service(workers=workers, worker_jobs=worker_jobs) as service:
        if worker_cores:
            service.pin_workers(worker_cores)
        yield service.url, service.admin_key, service


def run(
    world_name: str,
    *,
    url: str | None = None,
    api_key: str | None = None,
    workers: int = 2,
    worker_jobs: int | None = None,
    worker_cores: set[int] | None = None,
    resolution: tuple[int, int] | None = None,
    limit: int | None = None,
    show_progress: bool = True,
    render_first: bool = True,
    disappearance: bool = True,
    then: Callable[[Client, str, list[LabelledSegment]], dict[str, Any]] | None = None,
) -> dict[str, Any]:
    """Patrol, process, score. ``then(admin client, map id, labelled segments)`` runs while
    the service is still up (e.g. batch reclustering); its answer is under ``"then"``.

    With ``render_first`` every frame is rendered before the first POST, as a robot's frames
    come from its own computer: rendering while posting took about one of this machine's two
    cores away from the service for the whole patrol. Otherwise the frames are rendered and
    posted one by one, the simulator sharing the cores with the service."""
    world: World = load_world(world_name)
    camera: CameraSpec = world.camera.scaled(*resolution) if resolution else world.camera
    scenario = build_scenario(world)
    total = min(len(plan_views(world)), limit or 10**9)
    with _service(url, api_key, workers, worker_jobs, worker_cores) as (base, admin_key, service):
        with Client(base, admin_key) as admin:
            map_id = f"{world.name}-{int(time.time())}" if url else world.name
            robot_key = admin.create_key("robot", name="bench-discovery").api_key
            # every frame processed, as the paper's benchmarks do (the patrol's views are
            # keyframes anyway: 14 cm to 3 m apart)
            admin.put_map_settings(
                map_id, MapSettings(keyframes="all", disappearance=disappearance)
            )
            truths, job_ids, start = _post_patrol(
                base, robot_key, world, map_id, camera, scenario, limit=limit, total=total,
                render_first=render_first, show_progress=show_progress,
            )  # fmt: skip
            patrol_done = datetime.now(UTC)
            jobs = _wait(admin, job_ids, show_progress)
            admin.wait_idle(timeout_s=3600.0)  # the backtrack jobs the frames queued
            elapsed = time.monotonic() - start
            memory = _memory(service) if service else {}
            # every job's CPU (the frames', the backtrackings', the idle polling), which
            # the wall-clock rate of a shared machine shows only with its noise
            workers_now = service.child_pids("-m cli worker") if service else []
            worker_cpu = sum(cpu_s(p) for p in workers_now)
            summaries = [admin.get_frame(fid).summary for fid in truths]
            labelled, scores = score_map(admin, world, scenario, map_id, truths, camera)
            after = then(admin, map_id, labelled) if then else None
    runs = sum(s.icp_runs for s in summaries if s)
    hits = sum(s.icp_cache_hits for s in summaries if s)
    shared = sum(s.icp_shared for s in summaries if s)
    return {
        "world": world.name,
        "resolution": f"{camera.width}x{camera.height}",
        "frames": len(truths),
        "rendered_first": render_first,
        "jobs_failed": sum(j.state.value != "done" for j in jobs),
        **scores,
        "icp": {
            "runs": runs,
            "cache_hits": hits,
            "hit_rate": hits / (runs + hits) if runs + hits else 0.0,
            "shared_with_features": shared,
        },
        "throughput": {
            "frames_per_s_end_to_end": len(truths) / elapsed if elapsed else 0.0,
            **_throughput(jobs, summaries, patrol_done),
            "worker_cpu_s_per_frame_all_jobs": worker_cpu / len(truths) if truths else 0.0,
            "worker_jobs": worker_jobs,
            "worker_cores": sorted(worker_cores) if worker_cores else None,
        },
        "peak_memory_mb": memory,
        **({"then": after} if then else {}),
    }


def _post_patrol(
    base: str, robot_key: str, world: World, map_id: str, camera: CameraSpec, scenario: Any,
    *, limit: int | None, total: int, render_first: bool, show_progress: bool,
) -> tuple[dict[str, FrameTruth], list[str], float]:  # fmt: skip
    """POST the patrol's frames as the robot: (truth by frame id, the jobs queued, the
    monotonic time the first POST began)."""
    truths: dict[str, FrameTruth] = {}
    job_ids: list[str] = []
    with Client(base, robot_key) as robot:
        posted: Iterator[tuple[FrameTruth, FrameAccepted]]
        if render_first:
            uploads = deque(
                tqdm(
                    render_uploads(world, map_id=map_id, camera=camera, limit=limit,
                                   scenario=scenario),
                    total=total, desc="render", unit="frame", disable=not show_progress,
                )
            )  # fmt: skip
            posted = ((u.truth, post_upload(robot, u)) for u in _drain(uploads))
        else:
            posted = (
                (frame_truth(frame), accepted)
                for frame, accepted in patrol(world, robot, map_id=map_id, camera=camera,
                                              limit=limit, scenario=scenario)
            )  # fmt: skip
        start = time.monotonic()  # the generators post nothing before they are read
        desc = "post" if render_first else "patrol"
        bar = tqdm(total=total, desc=desc, unit="frame", disable=not show_progress)
        for truth, accepted in posted:
            truths[accepted.frame_id] = truth
            if accepted.job_id:  # else skipped at ingest (not with keyframes: all)
                job_ids.append(accepted.job_id)
            bar.update(1)
    bar.close()
    return truths, job_ids, start


def _throughput(jobs: list[Any], summaries: list[Any], patrol_done: datetime) -> dict[str, Any]:
    """The workers' speed from the jobs' spans and the frames' summaries."""
    spans = [(j.started_at, j.finished_at) for j in jobs if j.finished_at and j.started_at]
    durations = [(f - b).total_seconds() for b, f in spans]
    # jobs begun after the last POST: the worker no longer shares the cores with the API's
    # uploads (nor, rendering live, with the simulator), only with the database serving it
    alone = [(f - b).total_seconds() for b, f in spans if b >= patrol_done]
    cpu = [s.cpu_ms / 1000 for s in summaries if s and s.cpu_ms is not None]
    # the workers' throughput while they had frames: from the first job begun to the last
    # done (with several job slots a job's own time is its latency, not the throughput)
    busy = (max(f for _, f in spans) - min(b for b, _ in spans)).total_seconds() if spans else 0
    stages: dict[str, list[float]] = defaultdict(list)
    for s in summaries:
        for k, v in (s.timings_ms if s else {}).items():
            stages[k].append(v)
        if s and "features" in s.timings_ms:  # the feature map's own: less the ICP
            shared = s.timings_ms.get("icp_shared", 0.0)  # association took over
            stages["features_own"].append(s.timings_ms["features"] - shared)
            if "features_cpu" in s.timings_ms:
                stages["features_cpu_own"].append(s.timings_ms["features_cpu"] - shared)
    return {
        "worker_frames_per_s": len(spans) / busy if busy else 0.0,
        "worker_s_per_frame_median": statistics.median(durations) if durations else 0.0,
        "worker_s_per_frame_median_after_patrol": statistics.median(alone) if alone else 0.0,
        "jobs_after_patrol": len(alone),
        "stage_ms_median": {k: statistics.median(v) for k, v in sorted(stages.items())},
        "worker_cpu_s_per_frame_median": statistics.median(cpu) if cpu else 0.0,
    }


def score_map(
    admin: Client,
    world: World,
    scenario: Scenario,
    map_id: str,
    truths: dict[str, FrameTruth],
    camera: CameraSpec,
) -> tuple[list[LabelledSegment], dict[str, Any]]:
    """The frames' segments labelled with the ground truth, and the scores: segmentation
    (every frame in ``truths``: a skipped one found nothing), association, pairwise,
    counts, class mixes and splits, changes."""
    class_of = {o.object_id: o.class_index for o in scenario.objects}
    min_px = MIN_VISIBLE_PX * camera.width * camera.height / (640 * 480)
    labelled: list[LabelledSegment] = []
    seg_frames = []
    for fid, truth in truths.items():
        segments = admin.get_frame_segments(fid)
        placements = scenario.sessions[truth.session]
        labelled += label_segments(truth, segments, placements, class_of)
        objects = [
            v.box
            for v in truth.visible
            if v.pixels >= min_px and v.median_depth_m <= MAX_OBJECT_DEPTH_M
        ]
        seg_frames.append(([tuple(s.pixel_box) for s in segments], objects))
    visible: dict[int, set[int]] = defaultdict(set)
    for truth in truths.values():
        visible[truth.session] |= {
            v.object_id
            for v in truth.visible
            if v.pixels >= min_px and v.median_depth_m <= MAX_OBJECT_DEPTH_M
        }
    changes = {
        method: _changes(admin, world, map_id, scenario, labelled, visible, method)
        for method in ("graph", "disappearance", "fused")
    }  # (without a feature map, disappearance finds nothing and fused is graph)
    changes["fused"]["confirmed_only"] = _changes(
        admin, world, map_id, scenario, labelled, visible, "fused", confirmed_only=True
    )
    backtracked = disappearance_segments(admin, map_id, truths, scenario, min_px)
    good = [s for s in labelled if s.object_id is not None]
    seg_score = segmentation_score(seg_frames)
    pred_class = [s.segment.class_id for s in good]
    pred_inst = [s.segment.instance_id for s in good]
    gt_inst = [s.gt_instance for s in good]
    gt_cls = [s.gt_class for s in good]
    full = association_score(pred_class, gt_inst, gt_cls)
    names = [c.name for c in world.classes]
    inst_only = association_score(pred_inst, gt_inst, gt_cls)
    return labelled, {
        "segments": len(labelled),
        "bad_segments": len(labelled) - len(good),
        "segmentation": {
            "precision": seg_score.precision,
            "recall": seg_score.recall,
            "predicted": seg_score.predicted,
            "objects": seg_score.objects,
        },
        "association": {
            "classwise_precision": full.classwise_precision,
            "intra_instance_recall": full.intra_instance_recall,
            "inter_instance_recall": full.inter_instance_recall,
            "instance_only": {
                "classwise_precision": inst_only.classwise_precision,
                "intra_instance_recall": inst_only.intra_instance_recall,
                "inter_instance_recall": inst_only.inter_instance_recall,
            },
        },
        "pairwise": {
            "instances": vars(pairwise_score(pred_inst, gt_inst)),
            "classes": vars(pairwise_score(pred_class, gt_cls)),
        },
        "counts": {
            "true_instances": len(set(gt_inst)),
            "found_instances": len(set(pred_inst)),
            "true_classes": len(set(gt_cls)),
            "found_classes": len(set(pred_class)),
        },
        "class_mixes": class_mixes(pred_class, gt_cls, names),
        "class_splits": class_splits(pred_class, gt_cls, names),
        "changes": changes["fused"],
        "changes_by_method": changes,
        "disappearance": backtracked,
    }


def disappearance_segments(
    admin: Client,
    map_id: str,
    truths: dict[str, FrameTruth],
    scenario: Scenario,
    min_px: float,
) -> dict[str, Any]:
    """Mason 2012 Table I on the simulator: the segments the backtracking segmenter cut,
    against the objects that really went away (disappeared or moved in a later session, up
    to the session the event was noticed in) seen in the frames it looked back at, with the
    50-50 rule one to one."""
    session_of = {fid: t.session for fid, t in truths.items()}
    vanished: list[set[int]] = [set()] + [
        set(c["disappeared"]) | set(c["moved"]) for c in scenario.changes
    ]
    jobs = [
        j for j in admin.list_jobs(kind="backtrack")
        if j.result and j.params.get("kind", "disappeared") == "disappeared"
    ]  # fmt: skip
    every = admin.feature_events(map_id, start="2000-01-01T00:00:00Z").data
    events = [e for e in every if e.kind == "disappeared"]
    cut: dict[str, list[tuple[int, int, int, int]]] = defaultdict(list)
    for e in events:
        for s in e.segments:
            cut[s.frame_id].append(tuple(s.box))  # type: ignore[arg-type]
    looked: dict[str, int] = {}
    for j in jobs:
        at = session_of.get(str(j.params.get("frame_id")), 0)
        for fid in (j.result or {}).get("frames", []):
            looked[fid] = max(looked.get(fid, 0), at)
    frames = []
    on_vanished = 0
    for fid, upto in looked.items():
        truth = truths.get(fid)
        if truth is None:
            continue
        gone = set().union(*vanished[truth.session + 1 : upto + 1])
        objects = [v.box for v in truth.visible if v.object_id in gone and v.pixels >= min_px]
        frames.append((cut.get(fid, []), objects))
        ids = truth.object_ids
        for box in cut.get(fid, []):
            u0, v0, u1, v1 = box
            values = ids[v0:v1, u0:u1].reshape(-1)
            values = values[values > 0]
            if values.size and Counter(values.tolist()).most_common(1)[0][0] in gone:
                on_vanished += 1
    score = segmentation_score(frames)
    return {
        "tracker": tracker_scores(admin, events, truths),
        "events": len(events),
        "appeared_events": len(every) - len(events),
        "events_with_instance": sum(e.instance_id is not None for e in events),
        "frames_looked_at": len(looked),
        "segments": score.predicted,
        "segments_on_a_vanished_object": on_vanished,
        "objects": score.objects,
        "precision": score.precision,
        "recall": score.recall,
    }


def tracker_scores(
    admin: Client, events: list[FeatureEventPublic], truths: dict[str, FrameTruth]
) -> dict[str, Any]:
    """Mason 2012 Table II on the disappeared segments: ORB features recomputed on each
    segment (Sec. VII), visual words (K-means, W = 250), the DP tracker (alpha 9, theta 100,
    5000 scans, Sec. VIII-IX), pairwise precision / recall over the valid segments (those on
    an object); beside it the K-means baseline told the true number of objects."""
    per_segment: list[np.ndarray] = []
    truth_of: list[int] = []
    colors: dict[str, np.ndarray] = {}
    # in a fixed order: the tracker's result depends on its input's order, and the events'
    # segments come in the order the backtrack jobs happened to end in
    ordered = sorted((s for e in events for s in e.segments), key=lambda s: (s.frame_id, s.box))
    for seg in ordered:
        truth = truths.get(seg.frame_id)
        if truth is None:
            continue
        h, w = truth.object_ids.shape
        mask = rle_to_mask(seg.mask.model_dump(), w, h)
        values = truth.object_ids[mask]
        values = values[values > 0]
        if values.size == 0:
            continue  # invalid: on no object
        if seg.frame_id not in colors:
            colors[seg.frame_id] = decode_color(admin.get_frame_color(seg.frame_id))[0]
        _, desc = orb_features(colors[seg.frame_id], np.flatnonzero(mask.reshape(-1)),
                               tuple(seg.box))  # type: ignore[arg-type]  # fmt: skip
        if len(desc) == 0:
            continue
        per_segment.append(desc)
        truth_of.append(int(Counter(values.tolist()).most_common(1)[0][0]))
    out: dict[str, Any] = {"segments": len(per_segment), "objects": len(set(truth_of))}
    if len(per_segment) < 2:
        return out
    vocabulary = learn_vocabulary(per_segment)
    bags = vocabulary.bags(per_segment)
    dp = DPMultinomialMixture(alpha=9.0, theta=100.0, n_scans=5000, rng=0).fit(bags)
    km = kmeans_tv(bags.toarray(), len(set(truth_of)), rng=0)
    for name, labels in (("dp", dp.labels_.tolist()), ("kmeans", km.tolist())):
        score = pairwise_score(labels, truth_of)
        out[name] = {"precision": score.precision, "recall": score.recall,
                     "clusters": len(set(labels))}  # fmt: skip
    return out


def _held(
    groups: list[int | None], members: list[int | None], min_share: float
) -> list[tuple[int, int, list[tuple[int, int]]]]:
    """Per group holding more than one member kind (each with at least ``min_share`` of the
    group's segments): (group, its segments, [(member, segments)] largest first)."""
    per: dict[int, Counter[int]] = defaultdict(Counter)
    for g, m in zip(groups, members, strict=True):
        if g is not None and m is not None:
            per[g][m] += 1
    out = []
    for g, counts in per.items():
        total = sum(counts.values())
        kept = [(m, n) for m, n in counts.most_common() if n >= min_share * total]
        if len(kept) > 1:
            out.append((g, total, kept))
    return out


def class_mixes(
    found: list[int | None], true: list[int | None], names: list[str], min_share: float = 0.05
) -> list[dict[str, int]]:
    """The found classes holding segments of more than one true class (each true class
    with at least ``min_share`` of the found class's segments): true class name ->
    segments, largest mix first. What classwise precision counts, by name."""
    mixes = [{names[t]: n for t, n in kept} for _, _, kept in _held(found, true, min_share)]
    return sorted(mixes, key=lambda m: -sum(m.values()))


def class_splits(
    found: list[int | None], true: list[int | None], names: list[str], min_share: float = 0.05
) -> dict[str, list[int]]:
    """The true classes found as several classes (each with at least ``min_share`` of the
    true class's segments): name -> segments per found class, largest first. What
    inter-instance recall counts."""
    held = sorted(_held(true, found, min_share), key=lambda h: -h[1])
    return {names[t]: [n for _, n in kept] for t, _, kept in held}


def _drain(items: deque[Upload]) -> Iterator[Upload]:
    """The uploads in order, each let go (its images) once taken."""
    while items:
        yield items.popleft()


def _wait(admin: Client, job_ids: list[str], show_progress: bool) -> list[Any]:
    bar = tqdm(total=len(job_ids), desc="processing", unit="frame", disable=not show_progress)
    jobs = admin.wait_for_jobs(
        job_ids, timeout_s=math.inf, poll_s=0.5, on_finished=lambda _: bar.update(1)
    )
    bar.close()
    return jobs


def _memory(service: RunningService) -> dict[str, float]:
    out = {"api": max((peak_rss_mb(p) for p in service.child_pids("-m cli api")), default=0.0)}
    workers = service.child_pids("-m cli worker")
    out["worker_max"] = max((peak_rss_mb(p) for p in workers), default=0.0)
    db = service.child_pids("nx_27017")
    out["database"] = max((peak_rss_mb(p) for p in db), default=0.0)
    return out


def _changes(
    admin: Client,
    world: World,
    map_id: str,
    scenario: Any,
    labelled: list[LabelledSegment],
    visible: dict[int, set[int]],
    method: str = "fused",
    *,
    confirmed_only: bool = False,
) -> dict[str, Any]:
    """Service changes between consecutive sessions against the scenario's changes, by one
    method (``visible``: the objects in sight in each session, for ``change_causes``);
    ``confirmed_only`` keeps of the fused answer's disappearances and moves those both
    methods reported."""
    obj_of_instance: dict[int, Counter[int]] = defaultdict(Counter)
    for s in labelled:
        if s.object_id is not None and s.segment.instance_id is not None:
            obj_of_instance[s.segment.instance_id][s.object_id] += 1

    def obj(iid: int | None) -> int | None:
        counts = obj_of_instance.get(iid) if iid is not None else None
        return counts.most_common(1)[0][0] if counts else None

    predicted, actual = [], []
    for k in range(1, world.sessions):
        start = session_start(world, k)
        end = session_start(world, k + 1) if k + 1 < world.sessions else None
        answer = admin.changes(
            map_id, start=start.isoformat(), end=end.isoformat() if end else None, method=method
        )
        for change in answer.data:
            if confirmed_only and change.kind != "appeared" and not change.confirmed:
                continue
            predicted.append((k, change.kind, obj(change.instance_id), change.instance_id))
        gt = scenario.changes[k - 1]
        actual += [
            (k, kind, oid) for kind in ("moved", "disappeared", "appeared") for oid in gt[kind]
        ]
    strict = change_score(
        [(p[1], (p[0], p[2])) for p in predicted], [(a[1], (a[0], a[2])) for a in actual]
    )
    lenient = change_score(
        [("changed", (p[0], p[2])) for p in predicted], [("changed", (a[0], a[2])) for a in actual]
    )

    def session_of(stamp: datetime) -> int:
        return max(k for k in range(world.sessions) if session_start(world, k) <= stamp)

    causes = change_causes(predicted, actual, labelled, session_of, visible, scenario.sessions)
    truth = set(actual)
    by_kind = {
        kind: {
            "found": sum(1 for p in predicted if p[1] == kind),
            "right": sum(1 for p in predicted if p[1] == kind and p[:3] in truth),
            "true": sum(1 for a in actual if a[1] == kind),
        }
        for kind in ("appeared", "disappeared", "moved")
    }
    return {
        "by_kind": by_kind,
        "predicted": strict.predicted,
        "actual": strict.actual,
        "precision": strict.precision,
        "recall": strict.recall,
        "object_changed_precision": lenient.precision,
        "object_changed_recall": lenient.recall,
        "causes": causes,
        "observable": causes["observable"],
        "object_changed_recall_observable": (
            causes["observable_found"] / causes["observable"] if causes["observable"] else 0.0
        ),
    }


def _quality_rows(r: dict[str, Any]) -> list[tuple[str, str]]:
    """Segmentation, association and the graph's counts."""
    a, seg, pw = r["association"], r["segmentation"], r["pairwise"]
    io, inst, cls, counts = a["instance_only"], pw["instances"], pw["classes"], r["counts"]

    def prf(p: dict[str, float]) -> str:
        return f"{p['precision']:.3f} / {p['recall']:.3f} / {p['f1']:.3f}"

    return [
        ("segments (bad: non-object/undersegmented)", f"{r['segments']} ({r['bad_segments']})"),
        ("segmentation precision (50-50 rule)", f"{seg['precision']:.3f}"),
        ("segmentation recall (50-50 rule)", f"{seg['recall']:.3f}"),
        ("classwise precision", f"{a['classwise_precision']:.3f}"),
        ("intra-instance recall", f"{a['intra_instance_recall']:.3f}"),
        ("inter-instance recall", f"{a['inter_instance_recall']:.3f}"),
        ("  instance edges only: precision", f"{io['classwise_precision']:.3f}"),
        ("  instance edges only: intra-instance recall", f"{io['intra_instance_recall']:.3f}"),
        ("instances pairwise P / R / F", prf(inst)),
        ("instances adjusted Rand index", f"{inst['ari']:.3f}"),
        ("classes pairwise P / R / F", prf(cls)),
        ("classes adjusted Rand index", f"{cls['ari']:.3f}"),
        ("instances true / found", f"{counts['true_instances']} / {counts['found_instances']}"),
        ("classes true / found", f"{counts['true_classes']} / {counts['found_classes']}"),
    ]


def _change_rows(r: dict[str, Any]) -> list[tuple[str, str]]:
    """Change detection, by kind and by method."""
    ch = r["changes"]
    return [
        (
            "changes precision / recall (same kind)",
            f"{ch['precision']:.3f} / {ch['recall']:.3f} ({ch['predicted']} found, "
            f"{ch['actual']} true)",
        ),
        (
            "changes precision / recall (object changed)",
            f"{ch['object_changed_precision']:.3f} / {ch['object_changed_recall']:.3f}",
        ),
        (
            "  recall of the changes in sight (object changed)",
            f"{ch['object_changed_recall_observable']:.3f} ({ch['observable']} of "
            f"{ch['actual']} in sight)",
        ),
        (
            "  changes found / right / true, by kind",
            ", ".join(
                f"{k} {v['found']}/{v['right']}/{v['true']}" for k, v in ch["by_kind"].items()
            ),
        ),
        (
            "  changes P / R by method: graph | disappearance | fused | both agree",
            " | ".join(
                f"{m['precision']:.3f} / {m['recall']:.3f}"
                for m in (
                    *(r["changes_by_method"][k] for k in ("graph", "disappearance", "fused")),
                    r["changes_by_method"]["fused"]["confirmed_only"],
                )
            ),
        ),
        (
            "    same, object changed (any kind)",
            " | ".join(
                f"{m['object_changed_precision']:.3f} / {m['object_changed_recall']:.3f}"
                for m in (
                    *(r["changes_by_method"][k] for k in ("graph", "disappearance", "fused")),
                    r["changes_by_method"]["fused"]["confirmed_only"],
                )
            ),
        ),
        (
            "  by the disappearance method: found / right / true, by kind",
            ", ".join(
                f"{k} {v['found']}/{v['right']}/{v['true']}"
                for k, v in r["changes_by_method"]["disappearance"]["by_kind"].items()
            ),
        ),
    ]


def _disappearance_rows(r: dict[str, Any]) -> list[tuple[str, str]]:
    """Discovery by disappearance (Mason 2012 Tables I and II)."""
    return [
        (
            "disappearance segments P / R (Mason 2012 Table I)",
            f"{r['disappearance']['precision']:.3f} / {r['disappearance']['recall']:.3f} "
            f"({r['disappearance']['segments']} cut, "
            f"{r['disappearance']['segments_on_a_vanished_object']} on a vanished object, "
            f"{r['disappearance']['objects']} true, {r['disappearance']['events']} events; "
            f"{r['disappearance']['appeared_events']} appeared events)",
        ),
        (
            "disappearance tracker P / R, DP | K-means (Table II)",
            " | ".join(
                f"{t[k]['precision']:.3f} / {t[k]['recall']:.3f} ({t[k]['clusters']} clusters)"
                if k in t else "-"
                for k in ("dp", "kmeans")
                for t in [r["disappearance"]["tracker"]]
            )
            + f" over {r['disappearance']['tracker']['segments']} segments of "
            f"{r['disappearance']['tracker']['objects']} objects",
        ),
    ]


def _speed_rows(r: dict[str, Any]) -> list[tuple[str, str]]:
    """ICP, throughput and the workers' time a frame."""
    th = r["throughput"]
    return [
        (
            "ICP runs / cache hits (hit rate); runs the feature map made",
            f"{r['icp']['runs']} / {r['icp']['cache_hits']} ({r['icp']['hit_rate']:.2f}); "
            f"{r['icp'].get('shared_with_features', 0)}",
        ),
        (
            "frames/s end to end, from the first POST",
            f"{th['frames_per_s_end_to_end']:.2f}"
            + (" (all rendered first)" if r.get("rendered_first") else " (rendered while posting)"),
        ),
        (
            "workers' frames/s, first job to last",
            f"{th.get('worker_frames_per_s', 0.0):.2f} ("
            + (f"{th['worker_jobs']} jobs at a time, " if th.get("worker_jobs") else "")
            + (
                f"on cores {','.join(map(str, th['worker_cores']))})"
                if th.get("worker_cores")
                else "not pinned)"
            ),
        ),
        ("job s/frame, begun to done (median)", f"{th['worker_s_per_frame_median']:.3f}"),
        (
            "  CPU s/frame of the job's thread (median)",
            f"{th['worker_cpu_s_per_frame_median']:.3f}",
        ),
        (
            "  CPU s/frame of the worker processes, all jobs (mean)",
            f"{th.get('worker_cpu_s_per_frame_all_jobs', 0.0):.3f}",
        ),
        (
            "  of the jobs begun after the last POST",
            f"{th['worker_s_per_frame_median_after_patrol']:.3f} ({th['jobs_after_patrol']} jobs)",
        ),
    ]


def format_table(r: dict[str, Any]) -> str:
    """The figures as an aligned two-column table."""
    th = r["throughput"]
    rows = [*_quality_rows(r), *_change_rows(r), *_disappearance_rows(r), *_speed_rows(r)]
    for mix in r.get("class_mixes", [])[:8]:
        rows.append(("  one class found held", " + ".join(f"{k} {n}" for k, n in mix.items())))
    if r["peak_memory_mb"]:
        m = r["peak_memory_mb"]
        rows.append(
            (
                "peak memory MiB (api / worker / database)",
                f"{m['api']:.0f} / {m['worker_max']:.0f} / {m['database']:.0f}",
            )
        )
    head = (
        f"discovery benchmark: world {r['world']}, {r['frames']} frames at "
        f"{r['resolution']}, {r['jobs_failed']} failed jobs"
    )
    stages = ", ".join(f"{k} {v:.0f}" for k, v in th["stage_ms_median"].items())
    return "\n".join([head, *(f"{k:46s} {v}" for k, v in rows), f"stage ms (median): {stages}"])
