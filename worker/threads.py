"""How many cores one worker process uses for its native code.

A worker is meant to take one core (its job slots, worker/main.py, take turns on it):
scale out with more workers, not more native threads. Left alone, OpenBLAS, OpenMP and
OpenCV each start a thread per core, and on a small machine shared with the API and the
database those threads wait on each other. Open3D's oneTBB pool reads no environment
variable: it is sized from the cores the process may use when it starts, so it is started
while the process is allowed ``threads`` cores. The measurements are in
docs/benchmarks.md ("Figures moved out of the code")."""

from __future__ import annotations

import os
from typing import Any

import cv2
from threadpoolctl import threadpool_limits

#: The limiter, kept alive for the life of the process (threadpoolctl restores on release).
_held: list[Any] = []


#: read by OpenMP and BLAS runtimes when they load (Open3D links its own OpenMP, which
#: threadpoolctl cannot reach once loaded)
_THREAD_ENV = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


def limit_native_threads(threads: int) -> None:
    """Cap BLAS, OpenMP, OpenCV and Open3D's TBB at ``threads`` threads in this process:
    the libraries loaded already through threadpoolctl, those loaded later through the
    environment (so call it before importing the perception modules), TBB by starting it
    here (see the module docstring)."""
    if threads < 1:
        raise ValueError("threads must be at least 1")
    for name in _THREAD_ENV:
        os.environ[name] = str(threads)
    _held[:] = [threadpool_limits(limits=threads)]
    cv2.setNumThreads(threads)
    _start_tbb(threads)


def _start_tbb(threads: int) -> None:
    """Start Open3D's TBB pool with ``threads`` cores allowed (Linux), then allow all."""
    cores = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else []
    narrowed = len(cores) > threads
    if narrowed:
        os.sched_setaffinity(0, set(cores[:threads]))
    try:
        import numpy as np
        import open3d as o3d

        cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.eye(3)))
        cloud.estimate_normals()  # a parallel loop: the pool starts now
    finally:
        if narrowed:
            os.sched_setaffinity(0, set(cores))
