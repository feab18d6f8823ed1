"""Thread priorities for a worker's job slots (Linux; best effort).

With several slots on one core, the job holding a map's lock should run whenever it can:
every other job of the map waits for it. Python's GIL gives two CPU-bound threads turns of
5 ms each whatever their OS priority, but a thread the kernel rarely schedules rarely asks
for the GIL back. So the slot threads run at a higher nice value (``BACKGROUND_NICE``) and
a job inside ``urgent()`` at the process's own. Lowering a nice value needs CAP_SYS_NICE:
without it the first ``urgent()`` turns priorities off for the process. Measured in
docs/benchmarks.md ("Figures moved out of the code")."""

from __future__ import annotations

import logging
import os
import sys
import threading
from collections.abc import Iterator
from contextlib import contextmanager

log = logging.getLogger(__name__)

#: how much nicer than the process a slot thread runs outside ``urgent()``
BACKGROUND_NICE = 10

_state = {"enabled": False}
_BASE = os.getpriority(os.PRIO_PROCESS, 0) if sys.platform == "linux" else 0
_BACKGROUND = min(_BASE + BACKGROUND_NICE, 19)  # 19: the nicest Linux allows


def _set(nice: int) -> bool:
    """This thread's nice value (Linux: PRIO_PROCESS with a thread id is that thread)."""
    try:
        os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), nice)
    except OSError:
        return False
    return True


def enable_for_this_thread() -> None:
    """Run the calling slot thread in the background and turn priorities on."""
    if sys.platform != "linux":
        return
    if _set(_BACKGROUND):
        _state["enabled"] = True


def enabled() -> bool:
    return _state["enabled"]


@contextmanager
def urgent() -> Iterator[None]:
    """Run the block at the process's priority (no-op unless enabled)."""
    if not _state["enabled"]:
        yield
        return
    if not _set(_BASE):
        _state["enabled"] = False
        log.info("job slots run without priorities (lowering a nice value needs CAP_SYS_NICE)")
        yield
        return
    try:
        yield
    finally:
        _set(_BACKGROUND)
