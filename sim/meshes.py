"""Triangle meshes of the object shapes and furniture, in object-local coordinates: origin
at the centre of the bottom, z up, fitted to a (width, depth, height) box."""

from __future__ import annotations

import numpy as np

Mesh = tuple[np.ndarray, np.ndarray]  # vertices (N, 3) float64, triangles (M, 3) int32


def box(width: float, depth: float, height: float, *, z0: float = 0.0) -> Mesh:
    """Axis-aligned box with its bottom at ``z0``."""
    x, y = width / 2, depth / 2
    v = np.array(
        [[sx * x, sy * y, z] for z in (z0, z0 + height) for sy in (-1, 1) for sx in (-1, 1)],
        dtype=np.float64,
    )
    # vertex index: (z * 4) + (sy * 2) + sx with sx, sy, z in {0, 1}
    quads = [(0, 2, 3, 1), (4, 5, 7, 6), (0, 1, 5, 4), (2, 6, 7, 3), (0, 4, 6, 2), (1, 3, 7, 5)]
    tris = []
    for a, b, c, d in quads:
        tris += [(a, b, c), (a, c, d)]
    return v, np.array(tris, dtype=np.int32)


def lathe(profile: list[tuple[float, float]], segments: int = 40) -> Mesh:
    """Surface of revolution of (radius, z) profile points about the z axis."""
    angles = np.linspace(0, 2 * np.pi, segments, endpoint=False)
    ring = np.stack([np.cos(angles), np.sin(angles)], axis=1)
    verts: list[tuple[float, float, float]] = []
    tris: list[tuple[int, int, int]] = []
    index: list[list[int]] = []
    for r, z in profile:
        if r <= 1e-9:
            index.append([len(verts)] * segments)
            verts.append((0.0, 0.0, z))
        else:
            start = len(verts)
            verts += [(r * c, r * s, z) for c, s in ring]
            index.append(list(range(start, start + segments)))
    for i in range(len(profile) - 1):
        a, b = index[i], index[i + 1]
        for k in range(segments):
            k2 = (k + 1) % segments
            if a[k] != a[k2]:
                tris.append((a[k], a[k2], b[k2]))
            if b[k] != b[k2]:
                tris.append((a[k], b[k2], b[k]))
    return np.asarray(verts, dtype=np.float64), np.asarray(tris, dtype=np.int32)


def torus_arc(
    major: float, minor: float, start: float, stop: float, segments: int = 16, sides: int = 10
) -> Mesh:
    """Part of a torus in the x-z plane (a mug handle), centred on the origin."""
    u = np.linspace(start, stop, segments)
    w = np.linspace(0, 2 * np.pi, sides, endpoint=False)
    verts = []
    for a in u:
        centre = np.array([major * np.cos(a), 0.0, major * np.sin(a)])
        radial = np.array([np.cos(a), 0.0, np.sin(a)])
        for b in w:
            verts.append(centre + minor * (np.cos(b) * radial + np.sin(b) * np.array([0, 1, 0])))
    tris = []
    for i in range(segments - 1):
        for j in range(sides):
            j2 = (j + 1) % sides
            a, b = i * sides + j, i * sides + j2
            c, d = (i + 1) * sides + j, (i + 1) * sides + j2
            tris += [(a, b, d), (a, d, c)]
    return np.asarray(verts), np.asarray(tris, dtype=np.int32)


def merge(*meshes: Mesh) -> Mesh:
    verts, tris, offset = [], [], 0
    for v, t in meshes:
        verts.append(v)
        tris.append(t + offset)
        offset += len(v)
    return np.vstack(verts), np.vstack(tris).astype(np.int32)


def _scale_xy(mesh: Mesh, sx: float, sy: float) -> Mesh:
    v, t = mesh
    return v * np.array([sx, sy, 1.0]), t


def object_mesh(shape: str, size: tuple[float, float, float]) -> Mesh:
    """The mesh of one object class; ``size`` is (width, depth, height)."""
    w, d, h = size
    if shape in ("box", "book"):
        return box(w, d, h)
    if shape == "cylinder":
        r = d / 2
        return _scale_xy(lathe([(0, 0), (r, 0), (r, h), (0, h)]), w / d, 1.0)
    if shape == "cone":
        r = d / 2
        return _scale_xy(lathe([(0, 0), (r, 0), (0, h)]), w / d, 1.0)
    if shape == "sphere":
        r = h / 2
        phi = np.linspace(-np.pi / 2, np.pi / 2, 16)
        profile = [(r * np.cos(p), r + r * np.sin(p)) for p in phi]
        return _scale_xy(lathe(profile, 32), w / h, d / h)
    if shape == "bottle":
        r = d / 2
        profile = [
            (0, 0),
            (r, 0),
            (r, 0.6 * h),
            (0.75 * r, 0.72 * h),
            (0.35 * r, 0.82 * h),
            (0.35 * r, h),
            (0, h),
        ]
        return _scale_xy(lathe(profile), w / d, 1.0)
    if shape == "bowl":
        r, t = d / 2, min(0.006, d / 20)
        phi = np.linspace(0, np.pi / 2, 8)
        outer = [(0.45 * r + 0.55 * r * np.sin(p), h * (1 - np.cos(p))) for p in phi]
        inner = [(max(x - t, 0.0), max(z, t)) for x, z in reversed(outer)]
        return _scale_xy(lathe([(0, 0), *outer, *inner, (0, t)]), w / d, 1.0)
    if shape == "mug":
        r, t = d / 2, min(0.005, d / 16)
        body = lathe([(0, 0), (r, 0), (r, h), (r - t, h), (r - t, t), (0, t)])
        reach = max(w - d, 0.01)
        major = 0.3 * h
        handle = torus_arc(major, min(0.007, reach / 3), -np.pi / 2, np.pi / 2)
        hv, ht = handle
        hv = hv * np.array([reach / major, 1.0, 1.0]) + np.array([r - 0.002, 0.0, 0.55 * h])
        return merge(body, (hv, ht))
    raise ValueError(f"unknown shape {shape!r}")


def furniture_meshes(
    kind: str, width: float, depth: float, height: float, levels: tuple[float, ...]
) -> list[Mesh]:
    """Furniture in its local frame (centre of the footprint at the origin)."""
    board = 0.03
    if kind in ("table", "coffee_table"):
        leg = 0.05
        parts = [box(width, depth, board, z0=height - board)]
        for sx in (-1, 1):
            for sy in (-1, 1):
                v, t = box(leg, leg, height - board)
                parts.append((v + [sx * (width / 2 - leg), sy * (depth / 2 - leg), 0], t))
        return parts
    if kind == "counter":
        return [box(width, depth, height)]
    if kind == "shelf":
        parts = []
        for h in levels:
            parts.append(box(width, depth, board, z0=h - board))
        top = max(levels) + 0.05
        for sx in (-1, 1):
            v, t = box(0.02, depth, top)
            parts.append((v + [sx * (width / 2 + 0.01), 0, 0], t))
        v, t = box(width + 0.04, 0.01, top)  # back panel
        parts.append((v + [0, depth / 2 + 0.005, 0], t))
        return parts
    raise ValueError(f"unknown furniture kind {kind!r}")
