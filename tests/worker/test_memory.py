"""A worker keeps the memory its frames free for the next frame (worker/memory.py)."""

from __future__ import annotations

import ctypes
import json
import subprocess
import sys

import pytest

from worker import memory

# a frame's geometry, made in a thread as a job slot makes it; the page faults of the
# process per frame after the first (a fresh interpreter: the setting is process-wide)
PROBE = """
import json, resource, threading
import numpy as np
if {keep}:
    from worker.memory import keep_freed_memory
    assert keep_freed_memory()
from worker.pipeline import PipelineConfig, frame_geometry
depth = np.full((480, 640), 1500, np.uint16)
depth[200:300, 300:400] = 1200
color = np.zeros((480, 640, 3), np.uint8)
args = (color, depth, 1000.0, (525.0, 525.0, 319.5, 239.5), np.eye(4), PipelineConfig())
out = {{}}
def job():
    frame_geometry(*args)
    before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    for _ in range(4):
        frame_geometry(*args)
    out["faults"] = (resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before) / 4
t = threading.Thread(target=job)
t.start()
t.join()
print(json.dumps(out))
"""


def _faults_per_frame(keep: bool) -> float:
    out = subprocess.run(
        [sys.executable, "-c", PROBE.format(keep=keep)],
        capture_output=True, text=True, check=True, timeout=120,
    )  # fmt: skip
    return float(json.loads(out.stdout.strip().splitlines()[-1])["faults"])


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc malloc")
def test_frames_after_the_first_reuse_their_memory_instead_of_faulting_it_in_again() -> None:
    # measured: about 3,700 page faults a frame with glibc's defaults, 15 with the setting
    assert _faults_per_frame(keep=False) > 1000  # the probe sees what it is meant to
    assert _faults_per_frame(keep=True) < 200


def test_a_c_library_without_mallopt_leaves_malloc_alone(monkeypatch) -> None:
    def no_library(name: str) -> ctypes.CDLL:
        raise OSError(f"{name}: not found")

    monkeypatch.setattr(memory.ctypes, "CDLL", no_library)
    assert memory.keep_freed_memory() is False


FREEZE_PROBE = """
import gc, json
import worker.pipeline  # the perception code and the libraries it loads
from worker.memory import freeze_startup_objects
before = len(gc.get_objects())
frozen = freeze_startup_objects()
junk = [[i] for i in range(1000)]  # made afterwards: still the collector's
print(json.dumps({"before": before, "frozen": frozen, "after": len(gc.get_objects())}))
gc.unfreeze()
"""


def test_objects_alive_at_start_up_are_left_out_of_later_collections() -> None:
    out = subprocess.run(
        [sys.executable, "-c", FREEZE_PROBE],
        capture_output=True, text=True, check=True, timeout=120,
    )  # fmt: skip
    counts = json.loads(out.stdout.strip().splitlines()[-1])
    assert counts["frozen"] > 20000  # numpy, OpenCV and Open3D's modules, classes, functions
    assert counts["frozen"] >= 0.9 * counts["before"]
    # what the collector still walks: the objects made since, and little else
    assert 1000 <= counts["after"] < 1000 + 0.1 * counts["before"]
