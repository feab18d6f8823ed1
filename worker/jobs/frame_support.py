"""The supporting-plane pixels the pipeline found in recent frames (Mason 2014 Sec. IV, step
2a), kept by a worker for the backtracking segmenter (Mason 2012 Sec. VI), which masks
them. ``process_frame`` observes a frame's planes anyway; found again from the stored depth
(``worker.pipeline.support_pixels``: back-projection, normals, plane fits), they were a
large part of the backtracking's time (docs/benchmarks.md, twenty-second stop). Kept as
one bit a pixel (38 KB a 640 x 480 frame); the least recently used dropped beyond
``max_bytes``. A frame not held (another worker processed it, or it was dropped) has its
support found again, with the same result. Shared by a worker's job slots."""

from __future__ import annotations

import numpy as np

from worker.jobs.byte_lru import ByteLru

#: (frame id, depth blob id, ``worker.pipeline.support_key`` of the configuration)
Key = tuple[str, str, tuple[float, ...]]


class SupportCache:
    def __init__(self, max_bytes: int = 16 << 20) -> None:
        # (the packed bits, the frame's pixel count)
        self._lru: ByteLru[Key, tuple[np.ndarray, int]] = ByteLru(
            max_bytes, size=lambda held: held[0].nbytes
        )

    @property
    def hits(self) -> int:
        return self._lru.hits

    @property
    def misses(self) -> int:
        return self._lru.misses

    def clear(self) -> None:
        self._lru.clear()

    def put(self, key: Key, pixels: np.ndarray, size: int) -> None:
        """The support of a frame of ``size`` pixels: flat indices ``pixels``."""
        mask = np.zeros(size, bool)
        mask[pixels] = True
        self._lru.put(key, (np.packbits(mask), size))

    def get(self, key: Key) -> np.ndarray | None:
        """The frame's support pixels (sorted flat indices), or None when not held."""
        found = self._lru.get(key)
        if found is None:
            return None
        packed, size = found
        return np.flatnonzero(np.unpackbits(packed, count=size))


SUPPORT = SupportCache()
