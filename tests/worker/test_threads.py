"""A worker's native libraries are capped at the configured thread count."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from worker.threads import limit_native_threads

PROBE = """
import json, cv2, threadpoolctl
from worker.threads import limit_native_threads
limit_native_threads({n})
import worker.jobs  # as the worker does: the perception code (and OpenMP) loads after
info = threadpoolctl.threadpool_info()
print(json.dumps({{"libs": [[i["user_api"], i["num_threads"]] for i in info],
                   "cv2": cv2.getNumThreads()}}))
"""


def test_blas_openmp_and_opencv_take_one_thread_each() -> None:
    # unlimited, each takes one thread per core; a fresh interpreter because the limits
    # are process-wide and would leak into other tests
    out = subprocess.run(
        [sys.executable, "-c", PROBE.format(n=1)],
        capture_output=True, text=True, check=True, timeout=120,
    )  # fmt: skip
    seen = json.loads(out.stdout.strip().splitlines()[-1])
    apis = {api for api, _ in seen["libs"]}
    assert {"blas", "openmp"} <= apis
    assert all(n == 1 for _, n in seen["libs"]), seen
    assert seen["cv2"] == 1


TBB_PROBE = """
import json, os
from worker.threads import limit_native_threads
before = os.sched_getaffinity(0)
limit_native_threads({n})
import numpy as np
from worker.registration import IcpParams, PreparedCloud
tasks = len(os.listdir("/proc/self/task"))
rng = np.random.default_rng(0)
points = rng.uniform(-1, 1, (20000, 3)) * [1, 1, 0.05]
PreparedCloud(points, IcpParams())  # normals: one of Open3D's parallel (TBB) loops
print(json.dumps({{"new_threads": len(os.listdir("/proc/self/task")) - tasks,
                   "cores_kept": os.sched_getaffinity(0) == before}}))
"""


@pytest.mark.skipif(not hasattr(os, "sched_getaffinity"), reason="Linux affinity")
def test_open3d_parallel_loops_start_no_thread_and_all_cores_stay_allowed() -> None:
    if len(os.sched_getaffinity(0)) < 2:
        pytest.skip("needs two cores: with one, TBB starts no thread anyway")
    out = subprocess.run(
        [sys.executable, "-c", TBB_PROBE.format(n=1)],
        capture_output=True, text=True, check=True, timeout=120,
    )  # fmt: skip
    seen = json.loads(out.stdout.strip().splitlines()[-1])
    assert seen == {"new_threads": 0, "cores_kept": True}


def test_zero_threads_is_refused() -> None:
    with pytest.raises(ValueError, match="at least 1"):
        limit_native_threads(0)
