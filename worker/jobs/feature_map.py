"""The feature-map stage of ``process_frame`` (Mason 2012 Sec. V): the frame's ORB features
folded into the clusters around it, and ``backtrack`` jobs when clusters went (Sec. VI) or
came (the paper's future work, Sec. X: stably seen now where earlier frames saw empty).

Runs in the frame's FEATURES turn (``frame_order``), so a map's frames pass it in stamp
order.
Before the clusters are tested, those placed by the frames that placed most of the ones in
sight are moved into this frame's coordinates with ICP (``worker.registration``): a 2-D
localizer's error between visits (3 cm / 1.5 deg in the simulator) moves a small object's
features off it, and a place still occupied would look seen through. The alignment is the
one association makes of the same two frames (``FrameAlignments``: around the frame's
segments), which association then takes instead of running it again; a frame without
segments keeps no ICP cloud and aligns its whole view around the clusters.
The other placing frames are aligned through one of those, with the ICP cached between
the two (``_chained``): an object's clusters are placed by the few frames that first saw
it, each placing a handful, and never rank among the frames that placed a room's walls and
furniture. Clusters whose placing frame could not be aligned give no free-space evidence
in this frame."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, replace
from itertools import islice
from typing import Any, Protocol

import numpy as np

from models.clock import ts, utcnow
from models.depth_grid import APPEARED_AROUND_CELLS, saw_empty_views
from models.frames import FrameDoc
from models.world import MapSettings
from service.queue.registry import JobContext
from service.store.features import FeatureCell, cell_of, cells_of
from worker.feature_map import (
    CANDIDATE,
    GONE,
    HIDDEN,
    FeatureClusters,
    FeatureMapParams,
    detect_features,
    should_see,
    update_map,
)
from worker.jobs.associate import FrameAlignments, FrameClouds
from worker.registration import IcpResult, PreparedCloud, downsample, register

#: placing frames aligned per new frame (the ones that placed most clusters in sight) ...
ANCHORS_PER_FRAME = 2
#: ... each when it placed at least this many of them
MIN_ANCHOR_CLUSTERS = 10
#: disappeared clusters of this long before a frame seed its backtracking together (one
#: object's clusters are missed over several looks; a robot's visit to a place is minutes)
BACKTRACK_WINDOW_S = 3600.0
#: every n-th cluster's point gives ICP the region to align around
CENTRE_STRIDE = 4
#: clusters entering the map in one frame worth looking at for an appearance (the
#: backtracking segmenter keeps regions holding at least three) ...
MIN_APPEARED_CLUSTERS = 3
#: ... whose place earlier frames saw empty: how far back, how many frames
APPEAR_LOOKBACK_S = 7 * 86400.0
APPEAR_VIEWS = 60


@dataclass(frozen=True)
class FeatureStats:
    features: int
    clusters: int
    expected: int
    matched: int
    missed: int
    disappeared: int
    added: int
    stabilised: int
    aligned: int  # ICP runs with the frames that placed clusters in sight
    #: backtrack jobs to queue, as (job id, params): what went, what came (queued by
    #: ``process_frame`` once the frame's own segments are associated, so that an appeared
    #: object's segments in this frame can lend their instance)
    backtrack: list[tuple[str, dict[str, Any]]]


class StageTimer(Protocol):
    """What ``process_frame``'s timer offers: a context manager adding to a named stage."""

    def stage(self, name: str) -> Any: ...


class _NoTimer:
    @contextmanager
    def stage(self, name: str) -> Iterator[None]:
        yield


def params_for(settings: MapSettings) -> FeatureMapParams:
    return FeatureMapParams(stable_k=settings.feature_stability_k)


def into_frame(result: IcpResult, points: np.ndarray) -> np.ndarray | None:
    """Points placed from another frame moved into this frame's coordinates with the ICP
    of this frame onto that one (its inverse); None when ICP's correction was not
    accepted."""
    back = _back(result)
    return None if back is None else _moved(back, points)


def _back(result: IcpResult) -> np.ndarray | None:
    """The 4x4 of ``into_frame``: the inverse of an accepted ICP correction, else None."""
    return np.linalg.inv(result.transform) if result.accepted else None


def _moved(transform: np.ndarray, points: np.ndarray) -> np.ndarray:
    return np.asarray(points @ transform[:3, :3].T + transform[:3, 3])


def _chained(
    store: Any,
    table: _Table,
    anchors: np.ndarray,
    corrections: dict[int, np.ndarray],
    clouds: FrameClouds,
) -> dict[int, np.ndarray]:
    """For placing frames not aligned with this one: the 4x4 moving their points into
    this frame's coordinates through an aligned placing frame A, with the accepted ICP
    cached between the two (association's, made when the later of them was processed):
    B -> A by the cache, then A -> this frame. Two ICP errors (median 7 mm each on office)
    instead of two localization errors. One query for every pair; the first aligned frame
    (in the order they were aligned) that has a pair with B is used."""
    if not corrections or anchors.size == 0:
        return {}
    pkey = clouds.params.key()
    ids = {int(b): table.ids[int(b)] for b in anchors}
    docs = store.icp_cache.get_pairs(
        [(ids[b], table.ids[a]) for b in ids for a in corrections], pkey
    )
    out: dict[int, np.ndarray] = {}
    for b, frame_b in ids.items():
        for a, to_here in corrections.items():
            doc = docs.get((frame_b, table.ids[a]))
            if doc is not None and doc.accepted:
                out[b] = to_here @ doc.correction_for(frame_b)
                break
    return out


def _cells_in_view(
    pose: np.ndarray, points: np.ndarray, features: np.ndarray
) -> list[tuple[int, int]]:
    """The cells of the x-y box around the camera, what it sees and its features (every
    cell a new cluster can land in is read, so writing it back loses nothing)."""
    xy = np.vstack([points[::50, :2], features[:, :2], pose[None, :2, 3]])
    (x0, y0), (x1, y1) = xy.min(axis=0), xy.max(axis=0)
    a, b = cell_of(float(x0), float(y0))
    c, d = cell_of(float(x1), float(y1))
    return [(i, j) for i in range(a, c + 1) for j in range(b, d + 1)]


class _Table:
    """Frame ids <-> the integer keys ``worker.feature_map`` refers to frames by."""

    def __init__(self) -> None:
        self.ids: list[str] = []
        self._index: dict[str, int] = {}

    def key(self, frame_id: str) -> int:
        if frame_id not in self._index:
            self._index[frame_id] = len(self.ids)
            self.ids.append(frame_id)
        return self._index[frame_id]


def _decode(cells: list[FeatureCell], table: _Table, params: FeatureMapParams) -> FeatureClusters:
    parts = [FeatureClusters.empty(params)]
    for cell in cells:
        if cell.size == 0:
            continue
        a = dict(cell.arrays)
        keys = np.array([table.key(f) for f in cell.frame_ids] + [-1], dtype=np.int64)
        a["frames"] = keys[a["frames"]]  # -1 indexes the trailing -1
        a["anchor"] = keys[a["anchor"]]
        parts.append(FeatureClusters(**a))
    return FeatureClusters.concat(parts)


def _encode(
    clusters: FeatureClusters, where: np.ndarray, table: _Table, cells: set[tuple[int, int]]
) -> list[FeatureCell]:
    """The clusters split into their cells (``where``: each one's, ``cells_of``); ``cells``
    are also written when left empty."""
    rows = {cell: np.zeros(0, np.int64) for cell in cells}
    if len(where):
        codes = _cell_codes(np.asarray(where, np.int64))
        order = np.argsort(codes, kind="stable")  # each cell's rows together, in order
        starts = np.flatnonzero(np.r_[True, codes[order][1:] != codes[order][:-1]])
        for a, b in zip(starts.tolist(), [*starts[1:].tolist(), len(order)], strict=True):
            cx, cy = where[order[a]]
            rows[(int(cx), int(cy))] = order[a:b]
    out = []
    for cell in sorted(rows):
        part = clusters.take(rows[cell])
        used = np.unique(np.concatenate([part.frames.reshape(-1), part.anchor]))
        used = used[used >= 0]
        arrays = {
            f: getattr(part, f) for f in ("ids", "points", "descriptors", "n_descriptors", "seen",
                                          "missed", "state", "updated", "state_at")
        }  # fmt: skip
        arrays["frames"] = _local(part.frames, used)
        arrays["anchor"] = _local(part.anchor, used)
        out.append(FeatureCell(cell, arrays, [table.ids[int(k)] for k in used]))
    return out


def _in_cells(where: np.ndarray, cells: set[tuple[int, int]]) -> np.ndarray:
    """Per row of ``where`` ((N, 2) cells): whether it is one of ``cells``."""
    if not cells or not len(where):
        return np.zeros(len(where), bool)
    wanted = np.array(sorted(cells), dtype=np.int64)
    return np.isin(_cell_codes(np.asarray(where, np.int64)), _cell_codes(wanted))


def _cell_codes(cells: np.ndarray) -> np.ndarray:
    """One int64 per (N, 2) cell (a cell index is under 2**30 either way: 1 m cells)."""
    off = np.int64(1 << 30)
    return (cells[:, 0] + off) * (2 * off) + (cells[:, 1] + off)


def _local(keys: np.ndarray, used: np.ndarray) -> np.ndarray:
    """Table keys -> indices into ``used`` (sorted), -1 staying -1."""
    out = np.searchsorted(used, keys).astype(np.int64)
    out[keys < 0] = -1
    return out


def update(
    ctx: JobContext,
    frame: FrameDoc,
    gray: np.ndarray,
    depth_m: np.ndarray,
    pose: np.ndarray,
    points: np.ndarray,
    alignments: FrameAlignments,
    clouds: FrameClouds,
    settings: MapSettings,
    timer: StageTimer | None = None,
) -> FeatureStats | None:
    """Fold the frame into its map's feature map; None when it already was (a retry).
    ``alignments``: the frame's ICP with earlier frames, shared with association.
    ``timer`` is given the parts' times (stages ``features_orb``, ``_load``, ``_icp``,
    ``_sight``, ``_update``, ``_save``, ``_appeared``)."""
    store = ctx.store
    if frame.features_done:
        return None
    t = timer or _NoTimer()
    params = params_for(settings)
    intr = frame.intrinsics
    intrinsics = (intr.fx, intr.fy, intr.cx, intr.cy)
    with t.stage("features_orb"):
        features = detect_features(gray, depth_m, intrinsics, pose, n_features=params.n_features)
    with t.stage("features_load"):
        wanted = _cells_in_view(pose, points, features.points)
        table = _Table()
        cells = store.feature_cells.load(frame.map_id, wanted)
        clusters = _decode(cells, table, params)
    key = table.key(frame.id)
    stamp = ts(frame.stamp)

    # clusters into this frame's coordinates, anchor by anchor (module docstring)
    with t.stage("features_icp"):
        here = clusters.points.copy()
        first = should_see(clusters.points, pose, intrinsics, depth_m, params, free_space=False)
        aligned = np.zeros(len(clusters), bool)
        runs = 0
        in_sight = (first != HIDDEN) & (clusters.state != CANDIDATE)
        corrections: dict[int, np.ndarray] = {}  # anchor: its points -> this frame's
        if in_sight.any():
            mine = None
            counts = np.bincount(clusters.anchor[in_sight])
            for anchor in np.argsort(counts)[::-1][:ANCHORS_PER_FRAME]:
                if counts[anchor] < MIN_ANCHOR_CLUSTERS:
                    break
                if int(anchor) == key:
                    continue
                group = clusters.anchor == anchor
                result: IcpResult | None = None
                if alignments.cloud is not None:  # as association aligns (it reuses it)
                    done = alignments.align(store, table.ids[int(anchor)])
                    result = None if done is None else done[0]
                    runs += done is not None
                else:  # a frame without segments keeps no ICP cloud: its whole view
                    target = clouds.get(store, table.ids[int(anchor)])
                    if target is None:
                        continue
                    if mine is None:
                        mine = PreparedCloud(downsample(points, clouds.params.voxel_m),
                                             clouds.params)  # fmt: skip
                    around = clusters.points[in_sight & group][::CENTRE_STRIDE]
                    result = register(mine, target, clouds.params, centres=around)
                    runs += 1
                back = None if result is None else _back(result)
                if back is not None:
                    here[group] = _moved(back, clusters.points[group])
                    aligned |= group
                    corrections[int(anchor)] = back
            rest = np.unique(clusters.anchor[in_sight & ~aligned & (clusters.anchor != key)])
            for anchor, chain in _chained(store, table, rest, corrections, clouds).items():
                group = clusters.anchor == anchor
                here[group] = _moved(chain, clusters.points[group])
                aligned |= group
        aligned |= clusters.anchor == key
    view = replace(clusters, points=here)  # update_map copies what it changes
    # free-space evidence only where it was aligned, and where a miss can matter: a stable
    # cluster's (a candidate seen through is forgotten k looks later instead of at once)
    with t.stage("features_sight"):
        sight = should_see(here, pose, intrinsics, depth_m, params,
                           free_space=aligned & (clusters.state != CANDIDATE))  # fmt: skip

    def new_ids(n: int) -> np.ndarray:
        first_id = store.counters.next("feature_cluster", n) if n else 0
        return np.arange(first_id, first_id + n, dtype=np.int64)

    with t.stage("features_update"):
        result_map = update_map(view, features, sight, key, stamp, new_ids, params)
        after = result_map.clusters
        # put back the stored coordinates of the old clusters (new ones are in this
        # frame's): update_map keeps their order and puts the new ones last
        kept = np.isin(clusters.ids, after.ids)
        after.points[: int(kept.sum())] = clusters.points[kept]
    with t.stage("features_save"):
        # only the cells where something changed are written again (a dropped cluster's
        # cell is its stored one, a new cluster's its own)
        where = cells_of(after.points)
        touched = np.isin(clusters.ids, result_map.touched)
        dirty = {(int(a), int(b)) for a, b in cells_of(clusters.points[touched])}
        dirty |= {(int(a), int(b)) for a, b in where[np.isin(after.ids, result_map.added)]}
        keep = _in_cells(where, dirty)
        store.feature_cells.save(
            frame.map_id, _encode(after.take(keep), where[keep], table, dirty), utcnow()
        )
    jobs = []
    with t.stage("features_appeared"):
        if result_map.disappeared.size:
            recent = (after.state == GONE) & (after.state_at >= stamp - BACKTRACK_WINDOW_S)
            jobs.append(_backtrack(frame, "disappeared", after, recent, table, stamp))
        if result_map.stabilised.size >= MIN_APPEARED_CLUSTERS:
            # a candidate's state_at is when it was first seen (until it enters the map)
            first_seen = dict(zip(clusters.ids.tolist(), clusters.state_at.tolist(), strict=True))
            new = np.isin(after.ids, result_map.stabilised)
            came = _seen_empty_before(store, frame.map_id, after, new, first_seen, stamp)
            if came.sum() >= MIN_APPEARED_CLUSTERS:
                jobs.append(_backtrack(frame, "appeared", after, came, table, stamp))
    with t.stage("features_save"):
        store.frames.mark_features_done(frame.id)
    return FeatureStats(
        features=len(features.points),
        clusters=len(clusters),
        expected=int(result_map.expected.size),
        matched=int(result_map.matched.size),
        missed=int(result_map.missed.size),
        disappeared=int(result_map.disappeared.size),
        added=int(result_map.added.size),
        stabilised=int(result_map.stabilised.size),
        aligned=runs,
        backtrack=jobs,
    )


def _seen_empty_before(
    store: Any,
    map_id: str,
    clusters: FeatureClusters,
    chosen: np.ndarray,
    first_seen: dict[int, float],
    stamp: float,
) -> np.ndarray:
    """The chosen clusters whose place a frame before they were first seen saw empty (its
    depth beyond them all around, ``models.depth_grid.saw_empty``), looking back
    APPEAR_LOOKBACK_S and at most APPEAR_VIEWS frames: stably seen now, stably not there
    before (Mason 2012 Sec. X). A place never looked at before did not change."""
    idx = np.flatnonzero(chosen)
    firsts = np.array([first_seen.get(int(clusters.ids[i]), stamp) for i in idx])
    start = float(firsts.min())
    # read a page of what is looked at, not the default page (whose depth grids are most
    # of the cost when the window holds hundreds of frames)
    views = store.frames.views(map_id, start - APPEAR_LOOKBACK_S, start - 1e-6, page=APPEAR_VIEWS)
    looked = list(islice(views, APPEAR_VIEWS))
    hit = saw_empty_views(looked, clusters.points[idx], around_cells=APPEARED_AROUND_CELLS)
    out = np.zeros(len(clusters), bool)
    out[idx[hit.any(axis=0)]] = True
    return out


def _backtrack(
    frame: FrameDoc,
    kind: str,
    clusters: FeatureClusters,
    chosen: np.ndarray,
    table: _Table,
    stamp: float,
) -> tuple[str, dict[str, Any]]:
    """A ``backtrack`` job's id and params: ``disappeared`` seeded with every cluster around
    that went lately, ``appeared`` with the clusters that entered the map in this frame
    where earlier frames had seen the place empty."""
    seeds = [
        {
            "id": int(clusters.ids[i]),
            "point": [float(v) for v in clusters.points[i]],
            "anchor": table.ids[int(clusters.anchor[i])],
            "frames": [table.ids[int(k)] for k in clusters.frames[i] if k >= 0],
        }
        for i in np.flatnonzero(chosen)
    ]
    params = {"map_id": frame.map_id, "frame_id": frame.id, "stamp": stamp, "kind": kind,
              "seeds": seeds}  # fmt: skip
    prefix = "backtrack" if kind == "disappeared" else "appeared"
    return f"{prefix}-{frame.id}", params
