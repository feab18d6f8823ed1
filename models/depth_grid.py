"""A frame's depth image reduced to a grid of cell medians, as stored with frames (for "was
this place in sight?") and with keyframes (``service.store.keyframes``; compared by
``service.keyframe_rule``)."""

from __future__ import annotations

import numpy as np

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
