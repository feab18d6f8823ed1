"""Flat-sided or round: how a segment's side surface faces, as one number.

Deviation from the paper (Mason 2014 Sec. VI-B uses colour, dimensions and VFH only).
Objects of one colour and one size that differ in shape, a box and a cylinder, pass all
three tests (office world: the yellow box and yellow cylinder, both 12 cm, made 90 of the
90 wrong class edges and held classwise precision at 0.969). VFH does not separate them
(median chi-square box-box 174-224, box-cylinder 148-163). What does: the walls of a box
face at most two directions, 90 degrees apart, while a cylinder's face every direction
the camera sees. So the horizontal directions of the side normals, taken modulo 90
degrees, pile up for a box and spread for a cylinder.
"""

from __future__ import annotations

import numpy as np

from worker.normals import finite_with_normals

#: Side points: normals within this of horizontal (|n_z| below), above the plane by more
#: than ``SIDE_BASE_M`` and below the top by more than ``SIDE_TOP_M`` (the rims, where the
#: smoothed normals bend into the top face and the plane).
SIDE_MAX_NZ = 0.5
SIDE_BASE_M = 0.01
SIDE_TOP_M = 0.02
#: Fewer side points than this give no measure (a view of the top alone, a sliver).
MIN_SIDE_POINTS = 30
#: Half-width of the direction window, degrees (the normals' spread on one flat wall at
#: 2-3 m with Kinect noise).
WINDOW_DEG = 10
#: Segments at or above this are flat-sided, below it round. Uniform directions give
#: 21/90 = 0.23. Office world (192 frames, organized normals): yellow box views 0.41-0.78
#: (median 0.67), yellow cylinder views 0.26-0.40 (median 0.31); every split from 0.41 to
#: 0.44 removes all 90 wrong class edges and keeps inter-instance recall (0.857); 0.425 is
#: the middle of that range.
FLAT_SIDED_SPLIT = 0.425


def side_flatness(points: np.ndarray, normals: np.ndarray, plane_height: float) -> float | None:
    """Largest fraction of the side normals whose horizontal direction, modulo 90 degrees,
    falls in one ``WINDOW_DEG`` window; None with fewer than ``MIN_SIDE_POINTS`` sides.

    Parameters
    ----------
    points, normals : (N, 3) map-frame points of the segment and their unit normals (NaN
        where a normal is undefined)
    plane_height : height of the supporting plane (m)
    """
    points, normals = finite_with_normals(points, normals)
    if len(points) < MIN_SIDE_POINTS:
        return None
    z = points[:, 2]
    side = (
        (np.abs(normals[:, 2]) < SIDE_MAX_NZ)
        & (z > plane_height + SIDE_BASE_M)
        & (z < z.max() - SIDE_TOP_M)
    )
    count = int(side.sum())
    if count < MIN_SIDE_POINTS:
        return None
    azimuth = np.degrees(np.arctan2(normals[side, 1], normals[side, 0])) % 90.0
    per_degree = np.histogram(azimuth, bins=90, range=(0.0, 90.0))[0]
    wrapped = np.concatenate([per_degree, per_degree[: 2 * WINDOW_DEG]])
    windows = np.convolve(wrapped, np.ones(2 * WINDOW_DEG + 1), "valid")[:90]
    return float(windows.max() / count)


def same_side_shape(
    a: float | None, b: float | None, split: float | None = FLAT_SIDED_SPLIT
) -> bool:
    """False only when one segment is flat-sided and the other round (both measured)."""
    if split is None or a is None or b is None:
        return True
    return (a >= split) == (b >= split)
