"""Keyframes: which frames of a stream are worth the full pipeline (issue 23).

A camera at 30 frames/s sees nearly the same scene in consecutive frames; Mason 2014
processes a patrol's views, not a video. A frame is processed when the camera moved or
turned enough since the robot's last keyframe, or when its depth disagrees with what that
keyframe predicts for the new pose (something appeared, went or moved while the robot
stood still); otherwise it is skipped as near that keyframe. Decided at ingest
(``service.ingest``), so that a skipped frame costs no job: pure numpy, no I/O. The depth
test compares the frames' depth grids (``models.depth_grid``; ``predict``, ``disagreement``)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from models.frames import KeyframeDecision

#: The grid the depth test compares (cells of 4x4 pixels at 640x480).
KEYFRAME_GRID_SHAPE = (120, 160)
#: A prediction off by less than this many noise deviations of one reading agrees.
NOISE_DEVIATIONS = 4.0
#: Below this share of the frame's readings predicted by the keyframe, the views overlap
#: too little to compare: the frame is a keyframe.
MIN_OVERLAP = 0.5


@dataclass(frozen=True)
class KeyframeRule:
    """A map's keyframe settings (``MapSettings.keyframe_*``)."""

    distance_m: float = 0.05
    angle_deg: float = 5.0
    #: a frame this long after the keyframe is one whatever it sees: a parked robot's view
    #: stays current (a place seen empty again is evidence for the changes query)
    interval_s: float = 10.0
    #: share of compared cells that may disagree: fewer than a 10 cm object at 2 m leaves
    #: (29 pixels, 7 cells across through a 585-pixel lens; 5 x 5 = 25 of the 19,200
    #: cells once the neighbourhood test takes a cell off each side)
    depth_share: float = 0.001

@dataclass(frozen=True)
class View:
    """A frame as the test needs it: camera pose (map <- camera), intrinsics, depth grid,
    stamp (seconds)."""

    frame_id: str
    pose: np.ndarray  # 4x4
    intrinsics: tuple[float, float, float, float, int, int]  # fx, fy, cx, cy, width, height
    grid: np.ndarray  # uint16 mm, 0 = no reading
    stamp: float = 0.0


def motion(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    """Distance (m) and rotation angle (degrees) between two camera poses."""
    moved = float(np.linalg.norm(a[:3, 3] - b[:3, 3]))
    cos = (float(np.trace(a[:3, :3].T @ b[:3, :3])) - 1.0) / 2.0
    return moved, math.degrees(math.acos(min(max(cos, -1.0), 1.0)))


def noise_m(z: np.ndarray) -> np.ndarray:
    """Axial standard deviation of a Kinect reading at range z (m), Nguyen et al. 2012."""
    return 0.0012 + 0.0019 * (z - 0.4) ** 2


def predict(keyframe: View, pose: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """The keyframe's readings seen from ``pose`` with the keyframe's camera, as a depth
    grid of ``shape`` in metres (0: nothing predicted); the nearest reading wins a cell."""
    fx, fy, cx, cy, width, height = keyframe.intrinsics
    rows, cols = keyframe.grid.shape
    r, c = np.nonzero(keyframe.grid)
    z = keyframe.grid[r, c].astype(np.float64) / 1000.0
    u = (c + 0.5) * width / cols
    v = (r + 0.5) * height / rows
    cam = np.stack([(u - cx) * z / fx, (v - cy) * z / fy, z], axis=1)
    relative = np.linalg.inv(pose) @ keyframe.pose  # new camera <- keyframe camera
    p = cam @ relative[:3, :3].T + relative[:3, 3]
    ahead = p[:, 2] > 0.1
    p = p[ahead]
    u2 = fx * p[:, 0] / p[:, 2] + cx
    v2 = fy * p[:, 1] / p[:, 2] + cy
    out_rows, out_cols = shape
    col = np.floor(u2 * out_cols / width).astype(np.int64)
    row = np.floor(v2 * out_rows / height).astype(np.int64)
    inside = (col >= 0) & (col < out_cols) & (row >= 0) & (row < out_rows)
    flat = row[inside] * out_cols + col[inside]
    predicted = np.full(out_rows * out_cols, np.inf)
    np.minimum.at(predicted, flat, p[inside, 2])
    predicted[~np.isfinite(predicted)] = 0.0
    return predicted.reshape(shape)


def disagreement(grid: np.ndarray, predicted: np.ndarray) -> tuple[float, float]:
    """(share of the compared cells that disagree, share of the frame's readings that were
    compared): a cell with a reading and a prediction nearby disagrees when every
    prediction in its 3x3 neighbourhood is off by more than NOISE_DEVIATIONS deviations
    of the Kinect's axial noise at that range (Nguyen, Izadi & Lovell 2012: 1.2 mm + 1.9 mm
    (z - 0.4 m)^2; both readings are noisy, so their difference has sqrt(2) of it), so the
    half-cell shifts of a small motion at depth edges do not count."""
    z = grid.astype(np.float64) / 1000.0
    read = z > 0
    padded = np.pad(predicted, 1)
    h, w = predicted.shape
    best = np.full(z.shape, np.inf)
    any_prediction = np.zeros(z.shape, dtype=bool)
    for dr in range(3):
        for dc in range(3):
            p = padded[dr : dr + h, dc : dc + w]
            has = p > 0
            any_prediction |= has
            best = np.minimum(best, np.where(has, np.abs(z - p), np.inf))
    compared = read & any_prediction
    if not read.any():
        return 0.0, 0.0
    off = compared & (best > NOISE_DEVIATIONS * noise_m(z))
    overlap = float(compared.sum()) / float(read.sum())
    return float(off.sum()) / max(float(compared.sum()), 1.0), overlap


def decide(frame: View, keyframe: View | None, rule: KeyframeRule) -> KeyframeDecision:
    """Whether ``frame`` is processed, against the robot's last keyframe; the reason is one
    of first, moved, turned, interval, depth changed, too little overlap, near keyframe."""
    if keyframe is None:
        return KeyframeDecision(processed=True, reason="first")
    moved, turned = motion(keyframe.pose, frame.pose)
    found = KeyframeDecision(
        processed=True, reason="moved", near_frame_id=keyframe.frame_id,
        moved_m=round(moved, 4), turned_deg=round(turned, 3),
    )  # fmt: skip
    if moved >= rule.distance_m:
        return found
    if turned >= rule.angle_deg:
        return found.model_copy(update={"reason": "turned"})
    if abs(frame.stamp - keyframe.stamp) >= rule.interval_s:
        return found.model_copy(update={"reason": "interval"})
    share, overlap = disagreement(frame.grid, predict(keyframe, frame.pose, frame.grid.shape))
    found = found.model_copy(update={"depth_changed": round(share, 5)})
    if overlap < MIN_OVERLAP:
        return found.model_copy(update={"reason": "too little overlap"})
    if share > rule.depth_share:
        return found.model_copy(update={"reason": "depth changed"})
    return found.model_copy(update={"processed": False, "reason": "near keyframe"})
