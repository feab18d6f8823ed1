"""Builders of valid frames (meta + images) for API tests."""

from __future__ import annotations

import json
from datetime import UTC, datetime
from typing import Any

import numpy as np

from models.images import encode_color_png, encode_depth_png

WIDTH, HEIGHT = 64, 48
FOCAL = 50.0


def meta(**overrides: Any) -> dict[str, Any]:
    base: dict[str, Any] = {
        "robot_id": "r1",
        "map_id": "m1",
        "stamp": "2026-12-14T10:31:07Z",
        "intrinsics": {
            "fx": FOCAL,
            "fy": FOCAL,
            "cx": 31.5,
            "cy": 23.5,
            "width": WIDTH,
            "height": HEIGHT,
        },
        "depth_scale": 1000.0,
        "pose": {
            "position": {"x": 1.0, "y": 2.0, "z": 0.5},
            "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0},
        },
    }
    base.update(overrides)
    return base


def color_png(width: int = WIDTH, height: int = HEIGHT, seed: int = 0) -> bytes:
    rng = np.random.default_rng(seed)
    return encode_color_png(rng.integers(0, 256, (height, width, 3), dtype=np.uint8))


def depth_png(width: int = WIDTH, height: int = HEIGHT, mm: int = 2000) -> bytes:
    return encode_depth_png(np.full((height, width), mm, dtype=np.uint16))


def multipart(meta_obj: dict[str, Any] | str, color: bytes, depth: bytes) -> dict[str, Any]:
    text = meta_obj if isinstance(meta_obj, str) else json.dumps(meta_obj)
    return {
        "data": {"meta": text},
        "files": {"color": ("c.png", color, "image/png"), "depth": ("d.png", depth, "image/png")},
    }


def now_iso() -> str:
    return datetime.now(UTC).isoformat()
