"""The supporting-plane pixels the pipeline found in recent frames (Mason 2014 Sec. IV, step
2a), kept by a worker for the backtracking segmenter (Mason 2012 Sec. VI), which masks
them. ``process_frame`` observes a frame's planes anyway; found again from the stored depth
(``worker.pipeline.support_pixels``: back-projection, normals, plane fits), they were a
large part of the backtracking's time (docs/benchmarks.md, twenty-second stop). Kept as
one bit a pixel (38 KB a 640 x 480 frame); the least recently used dropped beyond
``max_bytes``. A frame not held (another
worker processed it, or it was dropped) has its support found again, with the same result.
Shared by a worker's job slots."""

from __future__ import annotations

import threading
from collections import OrderedDict

import numpy as np

#: (frame id, depth blob id, ``worker.pipeline.support_key`` of the configuration)
Key = tuple[str, str, tuple[float, ...]]


class SupportCache:
    def __init__(self, max_bytes: int = 16 << 20) -> None:
        self.max_bytes = max_bytes
        self._items: OrderedDict[Key, tuple[np.ndarray, int]] = OrderedDict()
        self._bytes = 0
        self._lock = threading.Lock()
        self.hits = self.misses = 0

    def clear(self) -> None:
        with self._lock:
            self._items.clear()
            self._bytes = 0
            self.hits = self.misses = 0

    def put(self, key: Key, pixels: np.ndarray, size: int) -> None:
        """The support of a frame of ``size`` pixels: flat indices ``pixels``."""
        mask = np.zeros(size, bool)
        mask[pixels] = True
        packed = np.packbits(mask)
        with self._lock:
            old = self._items.pop(key, None)
            self._bytes -= old[0].nbytes if old is not None else 0
            self._items[key] = (packed, size)
            self._bytes += packed.nbytes
            while self._bytes > self.max_bytes and len(self._items) > 1:
                _, (gone, _) = self._items.popitem(last=False)
                self._bytes -= gone.nbytes

    def get(self, key: Key) -> np.ndarray | None:
        """The frame's support pixels (sorted flat indices), or None when not held."""
        with self._lock:
            found = self._items.get(key)
            if found is None:
                self.misses += 1
                return None
            self.hits += 1
            self._items.move_to_end(key)
        packed, size = found
        return np.flatnonzero(np.unpackbits(packed, count=size))


SUPPORT = SupportCache()
