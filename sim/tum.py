"""TUM RGB-D layout: read a sequence (rgb/depth association, poses interpolated to the frame
stamp) and write one (the simulator's datasets).

Layout: ``rgb.txt`` and ``depth.txt`` ("timestamp filename"), ``groundtruth.txt``
("timestamp tx ty tz qx qy qz qw", map <- camera optical frame), images under ``rgb/`` and
``depth/``. Optional ``camera.json`` (fx, fy, cx, cy, width, height, depth_scale) and, for
simulated data, ``localization.txt`` (the noisy poses the robot reported; preferred).
"""

from __future__ import annotations

import bisect
import json
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from models.poses import quaternion_to_matrix
from worker.geometry import matrix_to_quaternion

#: rgb and depth images further apart than this are not paired (TUM's associate.py: 20 ms)
MAX_ASSOCIATION_S = 0.02
#: poses are interpolated only between samples at most this far apart
MAX_POSE_GAP_S = 0.5

#: Per-dataset defaults of the public TUM RGB-D benchmark (depth factor 5000 per metre).
TUM_DEFAULTS = {
    "freiburg1": dict(fx=517.3, fy=516.5, cx=318.6, cy=255.3),
    "freiburg2": dict(fx=520.9, fy=521.0, cx=325.1, cy=249.7),
    "freiburg3": dict(fx=535.4, fy=539.2, cx=320.1, cy=247.6),
}
TUM_DEPTH_SCALE = 5000.0


class SequenceError(ValueError):
    """The directory is not a readable TUM sequence."""


@dataclass(frozen=True)
class Camera:
    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int
    depth_scale: float
    #: camera.json's ``depth_registered_to_color`` (7-Scenes: false, raw Kinect depth)
    depth_registered: bool = True

    def intrinsics(self) -> dict[str, float | int]:
        return dict(
            fx=self.fx, fy=self.fy, cx=self.cx, cy=self.cy, width=self.width, height=self.height
        )


@dataclass(frozen=True)
class SequenceFrame:
    stamp: float
    rgb: Path
    depth: Path
    pose: np.ndarray  # 4x4 map <- camera


def read_list(path: Path) -> list[tuple[float, str]]:
    rows = []
    for n, line in enumerate(path.read_text().splitlines(), 1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        parts = line.split()
        try:
            rows.append((float(parts[0]), parts[1]))
        except (IndexError, ValueError) as exc:
            raise SequenceError(f"{path}:{n}: expected 'timestamp filename'") from exc
    return sorted(rows)


def read_poses(path: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Stamps (N,), positions (N, 3), quaternions (N, 4) in x, y, z, w order."""
    rows = []
    for n, line in enumerate(path.read_text().splitlines(), 1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        values = line.split()
        if len(values) != 8:
            raise SequenceError(f"{path}:{n}: expected 'timestamp tx ty tz qx qy qz qw'")
        rows.append([float(v) for v in values])
    if not rows:
        raise SequenceError(f"{path} has no poses")
    data = np.asarray(sorted(rows))
    return data[:, 0], data[:, 1:4], data[:, 4:8]


def slerp(q0: np.ndarray, q1: np.ndarray, t: float) -> np.ndarray:
    q0, q1 = q0 / np.linalg.norm(q0), q1 / np.linalg.norm(q1)
    dot = float(np.dot(q0, q1))
    if dot < 0:
        q1, dot = -q1, -dot
    if dot > 0.9995:
        q = q0 + t * (q1 - q0)
        return q / np.linalg.norm(q)
    theta = np.arccos(dot)
    return (np.sin((1 - t) * theta) * q0 + np.sin(t * theta) * q1) / np.sin(theta)


def interpolate_pose(
    stamps: np.ndarray, positions: np.ndarray, quats: np.ndarray, t: float
) -> np.ndarray | None:
    """Pose at ``t`` (linear position, slerp rotation); None outside the trajectory."""
    i = bisect.bisect_left(stamps.tolist(), t)
    if i < len(stamps) and abs(stamps[i] - t) < 1e-6:
        j = k = i
        alpha = 0.0
    elif 0 < i < len(stamps):
        j, k = i - 1, i
        if stamps[k] - stamps[j] > MAX_POSE_GAP_S:
            return None
        alpha = (t - stamps[j]) / (stamps[k] - stamps[j])
    else:
        return None
    pose = np.eye(4)
    pose[:3, 3] = (1 - alpha) * positions[j] + alpha * positions[k]
    pose[:3, :3] = quaternion_to_matrix(slerp(quats[j], quats[k], alpha))
    return pose


def read_camera(
    directory: Path, *, intrinsics: str | None = None, depth_scale: float | None = None
) -> Camera:
    """camera.json, else ``intrinsics`` "fx,fy,cx,cy[,width,height]", else TUM defaults by
    the sequence name (freiburg1/2/3)."""
    path = directory / "camera.json"
    if intrinsics:
        try:
            values = [float(v) for v in intrinsics.split(",")]
        except ValueError as exc:
            raise SequenceError("intrinsics must be fx,fy,cx,cy[,width,height]") from exc
        if len(values) not in (4, 6):
            raise SequenceError("intrinsics must be fx,fy,cx,cy[,width,height]")
        w, h = (int(values[4]), int(values[5])) if len(values) == 6 else (640, 480)
        fx, fy, cx, cy = values[:4]
        return Camera(fx, fy, cx, cy, w, h, depth_scale or TUM_DEPTH_SCALE)
    if path.is_file():
        cam = json.loads(path.read_text())
        return Camera(
            float(cam["fx"]),
            float(cam["fy"]),
            float(cam["cx"]),
            float(cam["cy"]),
            int(cam.get("width", 640)),
            int(cam.get("height", 480)),
            float(depth_scale or cam.get("depth_scale", TUM_DEPTH_SCALE)),
            bool(cam.get("depth_registered_to_color", True)),
        )
    for key, defaults in TUM_DEFAULTS.items():
        if key in str(directory.resolve()):
            d = defaults
            return Camera(
                d["fx"], d["fy"], d["cx"], d["cy"], 640, 480, depth_scale or TUM_DEPTH_SCALE
            )
    raise SequenceError(
        f"{directory}: no camera.json and not a freiburg1/2/3 sequence; pass --intrinsics"
    )


def read_sequence(directory: Path) -> Iterator[SequenceFrame]:
    """Associated frames with interpolated poses, in time order (unmatched ones skipped)."""
    directory = Path(directory)
    for name in ("rgb.txt", "depth.txt"):
        if not (directory / name).is_file():
            raise SequenceError(f"{directory} has no {name}: not a TUM RGB-D sequence")
    pose_file = directory / "localization.txt"
    if not pose_file.is_file():
        pose_file = directory / "groundtruth.txt"
    if not pose_file.is_file():
        raise SequenceError(f"{directory} has no groundtruth.txt")
    stamps, positions, quats = read_poses(pose_file)
    depth = read_list(directory / "depth.txt")
    depth_stamps = [d[0] for d in depth]
    for stamp, rgb_name in read_list(directory / "rgb.txt"):
        i = bisect.bisect_left(depth_stamps, stamp)
        best = min(
            (j for j in (i - 1, i) if 0 <= j < len(depth)),
            key=lambda j: abs(depth_stamps[j] - stamp),
            default=None,
        )
        if best is None or abs(depth_stamps[best] - stamp) > MAX_ASSOCIATION_S:
            continue
        pose = interpolate_pose(stamps, positions, quats, stamp)
        if pose is None:
            continue
        yield SequenceFrame(stamp, directory / rgb_name, directory / depth[best][1], pose)


def pose_line(stamp: float, pose: np.ndarray) -> str:
    q = matrix_to_quaternion(pose[:3, :3])
    t = pose[:3, 3]
    return (
        f"{stamp:.6f} {t[0]:.6f} {t[1]:.6f} {t[2]:.6f} {q[0]:.8f} {q[1]:.8f} {q[2]:.8f} {q[3]:.8f}"
    )
