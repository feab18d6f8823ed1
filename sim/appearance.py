"""Procedural surface colours in object-local coordinates (identical for every instance of a
class): solid, two-tone, stripes, a printed label band, a printed box."""

from __future__ import annotations

import zlib

import numpy as np

from sim.world import Appearance


def class_seed(name: str) -> int:
    return zlib.crc32(name.encode()) & 0x7FFFFFFF


def cell_hash(a: np.ndarray, b: np.ndarray, c: np.ndarray, seed: int) -> np.ndarray:
    """Deterministic pseudo-random values in [0, 1) per integer cell (a, b, c)."""
    h = (a.astype(np.int64) * 73856093) ^ (b.astype(np.int64) * 19349663)
    h ^= c.astype(np.int64) * 83492791
    h ^= seed
    h = (h ^ (h >> 13)) * 1274126177
    return ((h ^ (h >> 16)) & 0xFFFF).astype(np.float64) / 65536.0


def _palette(app: Appearance) -> np.ndarray:
    return np.asarray(app.colors, dtype=np.float64) / 255.0


def albedo(app: Appearance, local: np.ndarray, height: float, seed: int) -> np.ndarray:
    """RGB in [0, 1] at object-local points (N, 3) of a class of the given height."""
    colors = _palette(app)
    frac = np.clip(local[:, 2] / max(height, 1e-6), 0.0, 1.0)
    n = local.shape[0]
    if app.kind == "solid":
        return np.repeat(colors[:1], n, axis=0)
    if app.kind == "two_tone":  # colors[0] below the split, colors[1] above
        return np.where((frac < app.split)[:, None], colors[0], colors[1])
    if app.kind == "stripes":
        index = np.floor(local[:, 2] / app.period_m).astype(np.int64) % len(colors)
        return colors[index]
    angle = np.arctan2(local[:, 1], local[:, 0])
    radius = np.hypot(local[:, 0], local[:, 1])
    if app.kind == "label":  # colors[0] body, colors[1] label band, "print" in colors[-1]
        out = np.repeat(colors[:1], n, axis=0)
        lo, hi = app.band
        band = (frac >= lo) & (frac <= hi)
        out[band] = colors[1]
        if len(colors) > 2:
            arc = angle * np.maximum(radius, 1e-3)
            cu = np.floor(arc / 0.008)
            cv = np.floor(local[:, 2] / 0.006)
            text = band & (cell_hash(cu, cv, np.zeros_like(cu), seed) < 0.35)
            text &= (np.floor(local[:, 2] / 0.006) % 3) != 0  # gaps between "lines"
            out[text] = colors[2]
        return out
    # "print": boxes with blocks of colour, like a product carton
    cells = np.floor(local / 0.025)
    choice = cell_hash(cells[:, 0], cells[:, 1], cells[:, 2], seed)
    index = np.where(choice < 0.55, 0, 1 + (choice * 97).astype(np.int64) % (len(colors) - 1))
    return colors[index]


def textured(
    base: tuple[int, int, int],
    points: np.ndarray,
    seed: int,
    *,
    grain_m: float = 0.02,
    amount: float = 0.08,
) -> np.ndarray:
    """A furniture/room colour with mild procedural grain, so surfaces are not uniform."""
    colors = np.asarray(base, dtype=np.float64) / 255.0
    cells = np.floor(points / grain_m)
    noise = cell_hash(cells[:, 0], cells[:, 1], cells[:, 2], seed) - 0.5
    return np.clip(colors[None, :] * (1.0 + amount * noise[:, None]), 0.0, 1.0)
