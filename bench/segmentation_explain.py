"""Why a labelled object was missed (``objectworld bench segmentation mosd --explain``): the
scene is segmented again in this process by the worker's own pipeline with a trace of
every stage (``worker.segmentation.SegmentTrace``), and each object that no segment found
(one-to-one 50-50 matching) gets the first stage that lost it."""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from bench.metrics import fifty_fifty, match_one_to_one
from models.poses import pose_matrix
from service.images import decode_color, decode_depth
from sim.importer import LabelledScene
from worker.descriptors import pixel_box
from worker.pipeline import (
    FrameGeometry,
    PipelineConfig,
    find_segments,
    frame_geometry,
    observe_planes,
    planes_as_seen,
    update_plane_state,
)
from worker.segmentation import REASONS, SegmentMask, SegmentTrace

#: The causes, in the order they are tested; the first that holds is reported.
CAUSES = {
    "no_depth": "the sensor measured too little of it",
    "no_plane": "not above any supporting plane found",
    "not_above": "not above its plane by the noise threshold",
    "masked": "masked as depth edges or a structure",
    "merged": "merged with a neighbour",
    "cut": "cut into pieces",
    "dropped": "dropped by a rule",
    "taken": "its segment was matched to another object",
    "partial": "only a small part of it was segmented",
}
#: A stage keeps an object when it keeps at least this share of its pixels.
KEPT_SHARE = 0.3
#: An object is "standing on another object" when its base is this far above its plane.
ON_OBJECT_M = 0.03


@dataclass(frozen=True)
class SceneRun:
    """One scene through the pipeline in-process."""

    geom: FrameGeometry
    masks: list[SegmentMask]
    trace: SegmentTrace
    boxes: list[tuple[int, int, int, int]]  # the segments' boxes at the frame's resolution


@dataclass(frozen=True)
class Miss:
    scene: str
    label: int  # the object's lowest label
    cause: str  # a CAUSES key
    detail: str
    on_object: bool  # its base is ON_OBJECT_M or more above its plane


def _pose(meta: dict) -> np.ndarray:
    p = meta["pose"]
    return pose_matrix(
        tuple(p["position"][k] for k in "xyz"), tuple(p["orientation"][k] for k in "xyzw")
    )


def segment_scene(scene: LabelledScene, config: PipelineConfig | None = None) -> SceneRun:
    """The worker's steps 1-3 for a scene that is its own map (as the benchmark posts it)."""
    config = config or PipelineConfig()
    color, _ = decode_color(scene.color)
    depth = decode_depth(scene.depth)
    intr = scene.meta["intrinsics"]
    geom = frame_geometry(
        color, depth, float(scene.meta["depth_scale"]),
        (intr["fx"], intr["fy"], intr["cx"], intr["cy"]), _pose(scene.meta), config,
    )  # fmt: skip
    observations = observe_planes(geom, config)
    ids = iter(range(1, 1 << 30))
    update = update_plane_state([], observations, lambda: next(ids), config)
    seen = [(pid, o.hull) for pid, o in zip(update.observed, observations, strict=True)]
    trace = SegmentTrace()
    masks = find_segments(geom, planes_as_seen(update, observations, config), config, seen,
                          trace=trace)  # fmt: skip
    width = depth.shape[1]
    boxes = [  # of the outlines, as the service's segments (``describe_segment``)
        pixel_box(geom.full_pixels(m.pixels if m.outline is None else m.outline), width)
        for m in masks
    ]
    return SceneRun(geom, masks, trace, boxes)


def _box_of(pixels: np.ndarray, width: int, scale: int) -> tuple[int, int, int, int]:
    """A processing-resolution pixel set's box at the frame's resolution."""
    v, u = np.divmod(pixels, width)
    return (int(u.min()) * scale, int(v.min()) * scale,
            (int(u.max()) + 1) * scale, (int(v.max()) + 1) * scale)  # fmt: skip


def _covering(pieces: list[np.ndarray], size: int) -> np.ndarray:
    """The piece of each pixel (-1 for none)."""
    of = np.full(size, -1, dtype=np.int64)
    for k, p in enumerate(pieces):
        of[p] = k
    return of


def explain_scene(scene: LabelledScene, run: SceneRun) -> list[Miss]:
    """The objects of ``scene`` that no segment of ``run`` finds one to one, each with the
    first stage that lost it."""
    return explain_objects(scene.name, scene.object_masks(), run)


def explain_objects(name: str, objects: dict[int, np.ndarray], run: SceneRun) -> list[Miss]:
    """As ``explain_scene``, for any frame with true object masks (frame resolution)."""
    keys = sorted(objects)
    truth_boxes = [_mask_box(objects[k]) for k in keys]
    found = {t for _, t in match_one_to_one(run.boxes, truth_boxes)}
    geom, tr = run.geom, run.trace
    h, w = geom.shape
    s = geom.scale
    small = {k: objects[k][::s, ::s][:h, :w].reshape(-1) for k in keys}
    valid = np.isfinite(geom.depth_m.reshape(-1))
    owner = np.zeros(h * w, dtype=np.int64)
    for k in keys:
        owner[small[k]] = k
    misses = []
    for t, k in enumerate(keys):
        if t in found:
            continue
        pix = np.flatnonzero(small[k])
        cause, detail = _first_loss(k, pix, truth_boxes[t], run, valid, owner, small, w, s)
        heights = _heights_above_plane(tr, pix)
        on_object = bool(len(heights) and np.percentile(heights, 5) >= ON_OBJECT_M)
        misses.append(Miss(name, k, cause, detail, on_object))
    return misses


def _mask_box(mask: np.ndarray) -> tuple[int, int, int, int]:
    v, u = np.nonzero(mask)
    return (int(u.min()), int(v.min()), int(u.max()) + 1, int(v.max()) + 1)


def _heights_above_plane(tr: SegmentTrace, pix: np.ndarray) -> np.ndarray:
    """Heights of the object's pixels above the plane under them (where one is)."""
    if tr.height is None:
        return np.zeros(0)
    heights = tr.height[pix]
    return heights[np.isfinite(heights)]


def _first_loss(
    key: int,
    pix: np.ndarray,
    truth_box: tuple[int, int, int, int],
    run: SceneRun,
    valid: np.ndarray,
    owner: np.ndarray,
    small: dict[int, np.ndarray],
    width: int,
    scale: int,
) -> tuple[str, str]:
    tr = run.trace
    n = max(len(pix), 1)
    seen = pix[valid[pix]]
    if len(seen) < KEPT_SHARE * n:
        return "no_depth", f"{len(seen)} of {len(pix)} pixels have depth"
    if tr.plane_of is None:
        return "no_plane", "the frame has no supporting plane"
    over = seen[tr.plane_of[seen] >= 0]
    if len(over) < KEPT_SHARE * len(seen):
        return "no_plane", f"{len(over)} of {len(seen)} pixels over a plane's hull"
    assert tr.above is not None and tr.masked is not None
    above = over[tr.above[over]]
    if len(above) < KEPT_SHARE * len(seen):
        return "not_above", f"{len(above)} of {len(seen)} pixels above the threshold"
    kept = above[~tr.masked[above]]
    if len(kept) < KEPT_SHARE * len(seen):
        return "masked", f"{len(kept)} of {len(above)} candidate pixels masked"
    size = len(owner)
    stages = (("connected", tr.connected), ("split", tr.split), ("merged", tr.merged))
    pieces_of = {name: _covering(p or [], size) for name, p in stages}
    final = tr.merged or []
    of = pieces_of["merged"][pix]
    inside = of[of >= 0]
    if not len(inside):
        return "partial", "no piece holds any of it"
    counts = np.bincount(inside)
    best = int(np.argmax(counts))
    best_pix = final[best]
    box = _box_of(best_pix, width, scale)
    if fifty_fifty(box, truth_box):
        verdict = (tr.verdicts or [None] * len(final))[best]
        if verdict is not None:
            return "dropped", REASONS[verdict]
        return "taken", "a segment passes the 50-50 rule with it and with a neighbour"
    others = Counter(int(o) for o in owner[best_pix] if o and o != key)
    neighbours = [o for o, c in others.items() if c >= KEPT_SHARE * small[o].sum()]
    if neighbours:
        stage = "by merge_nested" if _apart_in(pieces_of["split"], pix, small, neighbours) else (
            "not cut at a crease" if tr.split is not tr.connected else "touching in the image")
        return "merged", f"with {', '.join(map(str, sorted(neighbours)))} ({stage})"
    share = counts / len(pix)
    parts = int((share >= 0.15).sum())
    if parts >= 2:
        where = "at creases" if _pieces_at(pieces_of["connected"], pix) < parts else "by edges"
        return "cut", f"{parts} pieces ({where})"
    return "partial", f"its largest piece holds {share.max():.0%} of it"


def _apart_in(of: np.ndarray, pix: np.ndarray, small: dict[int, np.ndarray],
              neighbours: list[int]) -> bool:  # fmt: skip
    """Whether at that stage the object's main piece held none of the neighbours' pixels."""
    mine = of[pix]
    mine = mine[mine >= 0]
    if not len(mine):
        return False
    main = int(np.bincount(mine).argmax())
    return all(not (of[np.flatnonzero(small[o])] == main).any() for o in neighbours)


def _pieces_at(of: np.ndarray, pix: np.ndarray) -> int:
    mine = of[pix]
    mine = mine[mine >= 0]
    return int((np.bincount(mine) >= 0.15 * len(pix)).sum()) if len(mine) else 0


def cause_table(misses: Iterable[Miss]) -> dict[str, int]:
    counts = Counter(m.cause for m in misses)
    return {c: counts.get(c, 0) for c in CAUSES}


def write_crops(scene: LabelledScene, run: SceneRun, misses: list[Miss], directory: Path) -> None:
    """One PNG per missed object: the object's surroundings, its outline (green), the
    pieces of the last stage over it (coloured; dropped ones hatched dark) and the cause."""
    directory.mkdir(parents=True, exist_ok=True)
    color, _ = decode_color(scene.color)
    image = cv2.cvtColor(color, cv2.COLOR_RGB2BGR)
    objects = scene.object_masks()
    geom, tr = run.geom, run.trace
    full_h, full_w = image.shape[:2]
    rng = np.random.default_rng(0)
    overlay = image.copy()
    for k, piece in enumerate(tr.merged or []):
        full = geom.full_pixels(piece)
        v, u = np.divmod(full, full_w)
        tint = rng.integers(60, 255, 3)
        if (tr.verdicts or [None])[k] is not None:
            tint = tint // 3
        overlay[v, u] = (0.45 * overlay[v, u] + 0.55 * tint).astype(np.uint8)
    for m in misses:
        mask = objects[m.label].astype(np.uint8)
        out = overlay.copy()
        contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
        cv2.drawContours(out, contours, -1, (0, 255, 0), 2)
        u0, v0, u1, v1 = _mask_box(mask.astype(bool))
        pad = 40
        rows = slice(max(v0 - pad, 0), min(v1 + pad, full_h))
        crop = out[rows, max(u0 - pad, 0) : min(u1 + pad, full_w)]
        crop = cv2.copyMakeBorder(crop, 22, 0, 0, 0, cv2.BORDER_CONSTANT, value=(0, 0, 0))
        text = f"{m.label}: {m.cause} {m.detail}"[:90]
        cv2.putText(crop, text, (3, 15), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (255, 255, 255), 1)
        cv2.imwrite(str(directory / f"{m.scene}_{m.label}_{m.cause}.png"), crop)
