"""Keep a worker's freed memory for its next frame instead of handing it back to the kernel.

A frame's arrays are large and short-lived, and a job slot's thread allocates from an
arena of its own. With glibc's defaults those blocks went back to the kernel when freed,
and each frame faulted in and zeroed the same pages again (tests/worker/test_memory.py
counts the faults). Also here: the objects alive once the worker's code is loaded are
frozen out of the garbage collector's full collections (``freeze_startup_objects``). The
measurements are in docs/benchmarks.md ("Figures moved out of the code")."""

from __future__ import annotations

import ctypes
import gc
import logging

log = logging.getLogger(__name__)

#: mallopt parameters (glibc malloc.h)
_M_TRIM_THRESHOLD = -1
_M_MMAP_THRESHOLD = -3
#: blocks below this come from the heap (glibc's ceiling for it on 64-bit systems) ...
MMAP_THRESHOLD_BYTES = 32 << 20
#: ... and up to this much free memory at its top stays with the process
TRIM_THRESHOLD_BYTES = 256 << 20


def keep_freed_memory() -> bool:
    """Raise glibc's mmap and trim thresholds for this process; False (and nothing done)
    where the C library is not glibc."""
    try:
        mallopt = ctypes.CDLL(None).mallopt  # the C library this process runs on
    except (OSError, AttributeError):
        log.debug("no mallopt in the C library: malloc thresholds left as they are")
        return False
    mallopt.argtypes = [ctypes.c_int, ctypes.c_int]
    mallopt.restype = ctypes.c_int
    ok = mallopt(_M_MMAP_THRESHOLD, MMAP_THRESHOLD_BYTES) == 1
    ok = mallopt(_M_TRIM_THRESHOLD, TRIM_THRESHOLD_BYTES) == 1 and ok
    return ok


def freeze_startup_objects() -> int:
    """Collect once, then move every object alive now (the imported libraries' modules,
    classes and functions) to the collector's permanent generation (``gc.freeze``): a
    full collection no longer walks them again. Call it once the worker has loaded its
    code. Returns how many objects were frozen."""
    gc.collect()
    gc.freeze()
    return gc.get_freeze_count()
