"""Per-segment descriptors (Mason 2014 Sec. VI): 1 cm voxel set, dimensions, 2-D footprint
and grid cells, RGB histogram (4 bins per channel), colour crop for the sliding-window
histogram match, ORB keypoints; plus mask run-length encoding."""

from __future__ import annotations

import zlib
from dataclasses import dataclass

import cv2
import numpy as np

VOXEL_BITS = 21
VOXEL_OFFSET = 1 << (VOXEL_BITS - 1)
VOXEL_MASK = (1 << VOXEL_BITS) - 1
HIST_BINS = 4  # per channel (Mason 2014 Sec. VI-B)
CROP_MAX_SIDE_PX = 96
CELL_OFFSET = 50_000


# -- voxels ----------------------------------------------------------------------------------
def voxel_keys(points: np.ndarray, voxel_m: float = 0.01) -> np.ndarray:
    """Sorted unique int64 keys of the voxels containing ``points`` (Mason 2014 Sec. VI-A:
    multiply by 100 and truncate to integers; only occupied voxels are kept)."""
    return np.unique(point_keys(points, voxel_m))


def point_keys(points: np.ndarray, voxel_m: float = 0.01) -> np.ndarray:
    """The voxel key of each point, in the points' order (repeats kept)."""
    if voxel_m <= 0:
        raise ValueError("voxel_m must be positive")
    ijk = np.floor(np.asarray(points, dtype=np.float64) / voxel_m).astype(np.int64) + VOXEL_OFFSET
    if (ijk < 0).any() or (ijk > VOXEL_MASK).any():
        raise ValueError("points outside the voxel key range (+-10 km at 1 cm)")
    return (ijk[:, 0] << (2 * VOXEL_BITS)) | (ijk[:, 1] << VOXEL_BITS) | ijk[:, 2]


def voxel_ijk(keys: np.ndarray) -> np.ndarray:
    """(N, 3) integer grid coordinates (offset by VOXEL_OFFSET) of voxel keys."""
    return np.stack(
        [
            (keys >> (2 * VOXEL_BITS)) & VOXEL_MASK,
            (keys >> VOXEL_BITS) & VOXEL_MASK,
            keys & VOXEL_MASK,
        ],
        axis=1,
    )


def voxel_centres(keys: np.ndarray, voxel_m: float = 0.01) -> np.ndarray:
    return (voxel_ijk(keys) - VOXEL_OFFSET + 0.5) * voxel_m


def encode_keys(keys: np.ndarray) -> bytes:
    """Compact bytes of sorted keys (delta-encoded, zlib)."""
    keys = np.asarray(keys, dtype=np.int64)
    deltas = np.diff(keys, prepend=np.int64(0))
    return zlib.compress(deltas.astype("<i8").tobytes(), 6)


def decode_keys(blob: bytes) -> np.ndarray:
    deltas = np.frombuffer(zlib.decompress(blob), dtype="<i8")
    return np.cumsum(deltas)


def transform_keys(keys: np.ndarray, transform: np.ndarray, voxel_m: float = 0.01) -> np.ndarray:
    """Voxel set moved by a rigid transform (voxel centres moved, then re-voxelised)."""
    return voxel_keys(moved_centres(keys, transform, voxel_m), voxel_m)


def moved_centres(keys: np.ndarray, transform: np.ndarray, voxel_m: float = 0.01) -> np.ndarray:
    """The voxels' centres moved by a rigid transform."""
    return voxel_centres(keys, voxel_m) @ transform[:3, :3].T + transform[:3, 3]


# -- geometry --------------------------------------------------------------------------------
@dataclass(frozen=True)
class Dimensions:
    """Height above the supporting plane, and the sides of the smallest footprint rectangle
    (width >= depth); volume is the voxelised volume (occupied 1 cm voxels)."""

    height: float
    width: float
    depth: float
    volume: float
    yaw_deg: float  # of the width axis
    center_x: float
    center_y: float


#: Points of the top layer lie within this many of their own vertical standard deviations
#: of the top (``top_of``).
TOP_LAYER_SIGMAS = 2.5
#: Vertical noise assumed at least this (the depth's 1 mm steps, a point seen edge-on).
MIN_VERTICAL_SIGMA_M = 0.001


def top_of(z: np.ndarray, sigma_z: np.ndarray | None = None, iterations: int = 4) -> float:
    """Height of a segment's top: the highest point, or, with each point's vertical noise
    ``sigma_z``, the noise-weighted mean of its top layer (points within TOP_LAYER_SIGMAS
    of it, and every point above), found by iterating from the highest point (on a flat
    top the iteration settles within 0.02 sigma of the surface wherever it starts; seen
    edge-on, from the highest point, it keeps the highest row of pixels).

    Why not the highest point: of n points on a flat top each seen with vertical noise
    sigma, the highest lies about sqrt(2 ln n) sigma above it (+2.5 to +3.2 sigma for
    50-1000 points), so a box's height depended on how steeply and from how far it was seen
    (the Kinect's axial noise grows with the square of the range, Nguyen et al. 2012):
    on generated world 100 two boxes of one class (74 mm) measured 75 mm on furniture
    0.94 m high and 80 mm on a coffee table seen from above. The top layer's mean has no
    such bias on a flat top; on a round one (a sphere's cap) it lies about 1.3 sigma low."""
    z = np.asarray(z, dtype=np.float64)
    if sigma_z is None:
        return float(z.max())
    sigma = np.maximum(np.asarray(sigma_z, dtype=np.float64), MIN_VERTICAL_SIGMA_M)
    weight = 1.0 / sigma**2
    top = float(z.max())
    for _ in range(iterations):
        layer = z >= top - TOP_LAYER_SIGMAS * sigma
        top = float(np.sum(weight[layer] * z[layer]) / np.sum(weight[layer]))
    return top


def dimensions(
    points: np.ndarray,
    plane_height: float,
    voxel_count: int,
    voxel_m: float = 0.01,
    sigma_z: np.ndarray | None = None,
) -> Dimensions:
    """``sigma_z``: each point's vertical noise (``top_of``); None: the height is the
    highest point's."""
    (cx, cy), (a, b), angle = cv2.minAreaRect(points[:, :2].astype(np.float32))
    width, depth, yaw = (a, b, angle) if a >= b else (b, a, angle + 90.0)
    return Dimensions(
        height=float(top_of(points[:, 2], sigma_z) - plane_height),
        width=float(width),
        depth=float(depth),
        volume=float(voxel_count * voxel_m**3),
        yaw_deg=float(yaw % 180.0),
        center_x=float(cx),
        center_y=float(cy),
    )


def footprint_cells(hull: np.ndarray, cell_m: float = 0.2, *, slack_m: float = 0.10) -> list[int]:
    """Grid cells (integer keys) under a footprint's bounding box grown by ``slack_m`` (the
    localization error allowed for): the spatial index that finds earlier segments in the
    same place without a map scan."""
    lo = np.floor((hull.min(axis=0) - slack_m) / cell_m).astype(int)
    hi = np.floor((hull.max(axis=0) + slack_m) / cell_m).astype(int)
    return [
        int((ix + CELL_OFFSET) * 2 * CELL_OFFSET + (iy + CELL_OFFSET))
        for ix in range(lo[0], hi[0] + 1)
        for iy in range(lo[1], hi[1] + 1)
    ]


# -- appearance ------------------------------------------------------------------------------
def color_histogram(rgb: np.ndarray, bins: int = HIST_BINS) -> np.ndarray:
    """Joint RGB histogram with ``bins`` per channel, normalised to sum 1."""
    q = (np.asarray(rgb, dtype=np.int64) * bins) // 256
    index = (q[:, 0] * bins + q[:, 1]) * bins + q[:, 2]
    hist = np.bincount(index, minlength=bins**3).astype(np.float64)
    total = hist.sum()
    return hist / total if total else hist


def bin_image(rgb: np.ndarray, bins: int = HIST_BINS) -> np.ndarray:
    """Per-pixel joint histogram bin of an (H, W, 3) image."""
    q = (rgb.astype(np.int64) * bins) // 256
    return (q[..., 0] * bins + q[..., 1]) * bins + q[..., 2]


def pixel_box(pixels: np.ndarray, width: int) -> tuple[int, int, int, int]:
    """(u0, v0, u1, v1) with exclusive upper bounds."""
    v, u = np.divmod(pixels, width)
    return int(u.min()), int(v.min()), int(u.max()) + 1, int(v.max()) + 1


def color_crop(
    color: np.ndarray,
    pixels: np.ndarray,
    box: tuple[int, int, int, int],
    max_side: int = CROP_MAX_SIDE_PX,
) -> tuple[np.ndarray, float]:
    """RGBA crop of the segment's box (alpha = mask), at most ``max_side`` pixels on a side;
    returns (crop, scale = crop pixels per image pixel)."""
    h, w = color.shape[:2]
    u0, v0, u1, v1 = box
    mask = np.zeros(h * w, dtype=np.uint8)
    mask[pixels] = 255
    mask = mask.reshape(h, w)[v0:v1, u0:u1]
    rgb = color[v0:v1, u0:u1]
    scale = min(1.0, max_side / max(u1 - u0, v1 - v0))
    if scale < 1.0:
        size = (max(1, round((u1 - u0) * scale)), max(1, round((v1 - v0) * scale)))
        rgb = cv2.resize(rgb, size, interpolation=cv2.INTER_AREA)
        mask = cv2.resize(mask, size, interpolation=cv2.INTER_NEAREST)
    return np.dstack([rgb, mask]), float(scale)


def orb_features(
    color: np.ndarray, pixels: np.ndarray, box: tuple[int, int, int, int], n_features: int = 100
) -> tuple[np.ndarray, np.ndarray]:
    """ORB keypoints (N, 2 image coords) and descriptors (N, 32 uint8) on the segment."""
    h, w = color.shape[:2]
    u0, v0, u1, v1 = box
    pad = 16
    a0, b0, a1, b1 = max(u0 - pad, 0), max(v0 - pad, 0), min(u1 + pad, w), min(v1 + pad, h)
    gray = cv2.cvtColor(np.ascontiguousarray(color[b0:b1, a0:a1]), cv2.COLOR_RGB2GRAY)
    mask = np.zeros(h * w, dtype=np.uint8)
    mask[pixels] = 255
    mask = np.ascontiguousarray(mask.reshape(h, w)[b0:b1, a0:a1])
    # ORB_create is missing from the cv2 stubs
    orb = cv2.ORB_create(nfeatures=n_features, edgeThreshold=8, patchSize=15)  # type: ignore[attr-defined]
    keypoints, descriptors = orb.detectAndCompute(gray, mask)
    if descriptors is None or not keypoints:
        return np.zeros((0, 2), np.float32), np.zeros((0, 32), np.uint8)
    xy = np.array([(k.pt[0] + a0, k.pt[1] + b0) for k in keypoints], dtype=np.float32)
    return xy, descriptors.astype(np.uint8)


# -- masks -----------------------------------------------------------------------------------
def mask_rle(pixels: np.ndarray, width: int) -> dict[str, object]:
    """Run-length encoding of a mask inside its box: row-major runs, starting with zeros."""
    u0, v0, u1, v1 = pixel_box(pixels, width)
    bw, bh = u1 - u0, v1 - v0
    v, u = np.divmod(pixels, width)
    inner = np.zeros(bw * bh, dtype=np.uint8)
    inner[(v - v0) * bw + (u - u0)] = 1
    edges = np.flatnonzero(inner[1:] != inner[:-1]) + 1
    runs = np.diff(np.concatenate([[0], edges, [inner.size]]))
    counts = ([0] if inner[0] else []) + [int(c) for c in runs]
    return {"box": [u0, v0, u1, v1], "counts": counts}


def rle_to_mask(rle: dict[str, object], width: int, height: int) -> np.ndarray:
    """Full-image boolean mask of a ``mask_rle`` encoding."""
    u0, v0, u1, v1 = (int(x) for x in rle["box"])  # type: ignore[attr-defined]
    bw, bh = u1 - u0, v1 - v0
    values = np.zeros(bw * bh, dtype=bool)
    pos, value = 0, False
    for count in rle["counts"]:  # type: ignore[attr-defined]
        values[pos : pos + int(count)] = value
        pos += int(count)
        value = not value
    out = np.zeros((height, width), dtype=bool)
    out[v0:v1, u0:u1] = values[: bw * bh].reshape(bh, bw)
    return out
