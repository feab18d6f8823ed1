"""A frame's depth image reduced to a grid of cell medians, as stored with frames (for "was
this place in sight?", ``saw_empty``) and with keyframes (``service.store.keyframes``;
compared by ``service.keyframe_rule``)."""

from __future__ import annotations

from typing import Any, TypedDict

import numpy as np

from models.poses import quaternion_to_matrix


class FrameView(TypedDict, total=False):
    """What ``saw_empty`` needs of a frame, as ``service/store/frames.py::views`` reads it:
    its id, pose and intrinsics (as in ``models.common``), stamp (epoch seconds), map,
    state, and its depth grid decoded (None for frames stored without one)."""

    id: str
    pose: dict[str, Any]
    intrinsics: dict[str, Any]
    stamp: float
    map_id: str
    state: str
    depth_grid: np.ndarray | None


#: cells of a frame's depth grid (rows, columns): 16 px cells at 640 x 480
DEPTH_GRID_SHAPE = (30, 40)


def depth_grid(depth_m: np.ndarray, shape: tuple[int, int] = DEPTH_GRID_SHAPE) -> np.ndarray:
    """A frame's depth (metres, 0 or NaN = no reading) as the median of each cell's readings
    (every second pixel each way), in millimetres (uint16, 0 = under half of them read).
    Kept with the frame so that "was this place in sight?" is answered without the image."""
    rows, cols = shape
    sampled = np.asarray(depth_m, dtype=np.float32)
    if sampled.shape[0] >= 2 * rows and sampled.shape[1] >= 2 * cols:
        sampled = sampled[::2, ::2]
    h, w = sampled.shape
    if h < rows or w < cols:
        return np.zeros(shape, dtype=np.uint16)  # too small to say anything
    ch, cw = h // rows, w // cols
    blocks = sampled[: ch * rows, : cw * cols].reshape(rows, ch, cols, cw)
    cells = blocks.transpose(0, 2, 1, 3).reshape(rows, cols, ch * cw)
    read = np.isfinite(cells) & (cells > 0)
    ordered = np.sort(np.where(read, cells, np.inf), axis=2)  # readings first
    count = read.sum(axis=2)
    median = np.take_along_axis(ordered, (count // 2)[..., None], axis=2)[..., 0]
    grid = np.where(count * 2 >= ch * cw, np.round(median * 1000.0), 0)
    return np.clip(grid, 0, 65535).astype(np.uint16)


#: a place is seen empty when the frame's depth there is at least this much beyond it
EMPTY_BEYOND_M = 0.02
#: "Appeared" needs the place seen empty before with every depth reading within this many
#: grid cells of it beyond it too (16 px cells at 640x480: 2 cells are 13 cm at 2 m): with
#: 3 cm / 1.5 deg localization error an earlier frame's projection of a small object's
#: place often lands beside it, on the table behind, though the object stood there unseen
#: (measured: docs/benchmarks.md, "Figures moved out of the code").
APPEARED_AROUND_CELLS = 2


def _reading(
    view: FrameView, p: dict[str, float], max_range_m: float
) -> tuple[float, float | None, int, int] | None:
    """Where ``p`` falls in the frame: (its depth in the camera, the depth grid's reading
    there in metres or None for a frame without a grid, grid row, grid column), or None
    when it is outside the image (less a 5 % margin) or sensor range."""
    pose, intr = view["pose"], view["intrinsics"]
    q = pose["orientation"]
    x, y, z, w = q["x"], q["y"], q["z"], q["w"]
    # rotation matrix of the camera (map <- camera), then map -> camera = R^T (p - t)
    r = [
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ]
    d = [
        p["x"] - pose["position"]["x"],
        p["y"] - pose["position"]["y"],
        p["z"] - pose["position"]["z"],
    ]
    cam = [sum(r[i][k] * d[i] for i in range(3)) for k in range(3)]
    if not 0.3 < cam[2] <= max_range_m:
        return None
    u = intr["fx"] * cam[0] / cam[2] + intr["cx"]
    v = intr["fy"] * cam[1] / cam[2] + intr["cy"]
    margin = 0.05
    inside = (
        margin * intr["width"] <= u <= (1 - margin) * intr["width"]
        and margin * intr["height"] <= v <= (1 - margin) * intr["height"]
    )
    if not inside:
        return None
    rows, cols = DEPTH_GRID_SHAPE
    grid = view.get("depth_grid")
    if grid is not None:
        rows, cols = grid.shape
    row = min(int(v / intr["height"] * rows), rows - 1)
    col = min(int(u / intr["width"] * cols), cols - 1)
    reading = None if grid is None else float(grid[row, col]) / 1000.0
    return cam[2], reading, row, col


def saw_empty(
    view: FrameView,
    p: dict[str, float],
    *,
    max_range_m: float = 3.5,
    around_cells: int = 0,
) -> bool:
    """Did a frame (pose + intrinsics) see the place ``p`` empty: inside its image, within
    sensor range, and (frames with a depth grid, ``models.depth_grid``) with the
    depth there at least EMPTY_BEYOND_M beyond ``p``, the object's centre? Where the object
    still stands the reading is its front, nearer than its centre (it was only missed by
    segmentation); behind something nearer or with no reading the place was not seen.
    (Mason 2012 Sec. III: an object that should be seen but is not.) With
    ``around_cells`` every reading within that many grid cells must lie beyond it too
    (APPEARED_AROUND_CELLS)."""
    at = _reading(view, p, max_range_m)
    if at is None:
        return False
    depth, reading, row, col = at
    grid = view.get("depth_grid")
    if reading is None or grid is None:
        return True
    if not (reading > 0 and reading >= depth + EMPTY_BEYOND_M):
        return False
    k = around_cells  # ... and so is every reading around it (cells with none do not count)
    window = grid[max(row - k, 0) : row + k + 1, max(col - k, 0) : col + k + 1] / 1000.0
    return bool((window[window > 0] >= depth + EMPTY_BEYOND_M).all())


#: a place is hidden from a frame when its depth reading there is nearer than the place by
#: more than this: an object's front is at most its half-depth nearer than its centre
#: (the simulator's and the tabletop sets' objects are up to about 30 cm across)
HIDDEN_NEARER_M = 0.15


def in_sight(view: FrameView, p: dict[str, float], *, max_range_m: float = 3.5) -> bool:
    """Did the frame have the place ``p`` in sight: inside its image, within sensor range,
    and (with a depth grid) a reading there no nearer than HIDDEN_NEARER_M before it, so
    that an object standing at ``p`` would have been in the image, not behind another?
    Empty or not: the question is whether it could have been segmented."""
    at = _reading(view, p, max_range_m)
    if at is None:
        return False
    depth, reading, _, _ = at
    return reading is None or (reading > 0 and reading >= depth - HIDDEN_NEARER_M)


def saw_empty_many(
    view: FrameView,
    points: np.ndarray,
    *,
    max_range_m: float = 3.5,
    around_cells: int = 0,
) -> np.ndarray:
    """``saw_empty`` for many map points (N, 3) at once: one frame's verdict on each.
    (``saw_empty`` stays plain Python: the changes query asks it of one place at a time,
    24 us a call against 215 us for this on one point.)"""
    return saw_empty_views([view], points, max_range_m=max_range_m, around_cells=around_cells)[0]


def saw_empty_views(
    views: list[FrameView],
    points: np.ndarray,
    *,
    max_range_m: float = 3.5,
    around_cells: int = 0,
) -> np.ndarray:
    """``saw_empty_many`` of each view, for all of them at once: (len(views), N) verdicts
    (the feature map asks tens of frames about the same few points,
    ``worker.jobs.feature_map``, and a frame's call costs about as much whatever its
    points)."""
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    out = np.zeros((len(views), len(pts)), bool)
    grids = [v.get("depth_grid") for v in views]
    shapes = [None if g is None else g.shape for g in grids]
    for shape in set(shapes):  # one batch per grid shape (all but a few share one)
        idx = [i for i, s in enumerate(shapes) if s == shape]
        out[idx] = _saw_empty_batch([views[i] for i in idx], pts, max_range_m, around_cells)
    return out


def _saw_empty_batch(
    views: list[FrameView], pts: np.ndarray, max_range_m: float, k: int
) -> np.ndarray:
    """``saw_empty_views`` of views whose grids share a shape (or that all have none)."""
    rot = np.stack([
        quaternion_to_matrix(tuple(v["pose"]["orientation"][a] for a in "xyzw")) for v in views
    ])  # fmt: skip
    t = np.array([[v["pose"]["position"][a] for a in "xyz"] for v in views])
    intr = {
        f: np.array([float(v["intrinsics"][f]) for v in views])[:, None]
        for f in ("fx", "fy", "cx", "cy", "width", "height")
    }
    cam = np.einsum("vnj,vjk->vnk", pts[None, :, :] - t[:, None, :], rot)  # (V, N, 3)
    depth = cam[..., 2]
    near = (depth > 0.3) & (depth <= max_range_m)
    safe = np.where(near, depth, 1.0)
    u = intr["fx"] * cam[..., 0] / safe + intr["cx"]
    v = intr["fy"] * cam[..., 1] / safe + intr["cy"]
    margin = 0.05
    inside = near & (margin * intr["width"] <= u) & (u <= (1 - margin) * intr["width"])
    inside &= (margin * intr["height"] <= v) & (v <= (1 - margin) * intr["height"])
    if views[0].get("depth_grid") is None:
        return inside
    grids = np.stack([np.asarray(x["depth_grid"]) for x in views]).astype(np.float64) / 1000.0
    _, rows, cols = grids.shape
    row = np.clip((v / intr["height"] * rows).astype(int), 0, rows - 1)
    col = np.clip((u / intr["width"] * cols).astype(int), 0, cols - 1)
    which = np.arange(len(views))[:, None]
    reading = grids[which, row, col]
    beyond = inside & (reading > 0) & (reading >= depth + EMPTY_BEYOND_M)
    if k and beyond.any():
        # the nearest reading within k cells of each candidate (cells with none do not count)
        padded = np.pad(np.where(grids > 0, grids, np.inf), ((0, 0), (k, k), (k, k)),
                        constant_values=np.inf)  # fmt: skip
        vi, ni = np.nonzero(beyond)
        offs = np.arange(2 * k + 1)
        rr = row[vi, ni][:, None, None] + offs[None, :, None]
        cc = col[vi, ni][:, None, None] + offs[None, None, :]
        nearest = padded[vi[:, None, None], rr, cc].min(axis=(1, 2))
        beyond[vi, ni] = nearest >= depth[vi, ni] + EMPTY_BEYOND_M
    return beyond
