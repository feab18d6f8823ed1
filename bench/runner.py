"""Start ``objectworld up`` on a fresh embedded database for a benchmark, and read process
memory; shared by the benchmark scripts."""

from __future__ import annotations

import os
import secrets
import shutil
import signal
import subprocess
import sys
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

from api.client import Client
from service.embedded import free_port


@dataclass
class RunningService:
    url: str
    admin_key: str
    process: subprocess.Popen[bytes]
    data_dir: Path

    def child_pids(self, needle: str) -> list[int]:
        """Pids of the supervisor's children whose command line contains ``needle``."""
        found = []
        for entry in Path("/proc").iterdir():
            if not entry.name.isdigit():
                continue
            try:
                stat = (entry / "stat").read_text()
                cmdline = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode()
            except OSError:
                continue
            ppid = int(stat.rsplit(")", 1)[1].split()[1])
            if ppid == self.process.pid and needle in cmdline:
                found.append(int(entry.name))
        return sorted(found)

    def pin_workers(self, cores: set[int]) -> None:
        """Every thread of the workers on ``cores``, and the rest of the service (supervisor,
        API, database, scheduler) and this process on the other cores, so that the workers'
        figures are those of these cores alone (Linux)."""
        allowed = os.sched_getaffinity(0)
        if not cores or not cores <= allowed:
            raise SystemExit(f"--worker-cores must be among this machine's cores {sorted(allowed)}")
        rest = allowed - cores or allowed
        workers = set(self.child_pids("-m cli worker"))
        others = set(self.child_pids("")) - workers | {self.process.pid, os.getpid()}
        for pids, where in ((workers, cores), (others, rest)):
            for pid in pids:
                for task in Path(f"/proc/{pid}/task").iterdir():
                    try:
                        os.sched_setaffinity(int(task.name), where)
                    except OSError:  # the thread ended meanwhile
                        pass


def rss_mb(pid: int) -> float:
    """Resident memory of a process in MiB (0 if it is gone)."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    except OSError:
        pass
    return 0.0


def peak_rss_mb(pid: int) -> float:
    """Peak resident memory (VmHWM) of a process in MiB."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024
    except OSError:
        pass
    return 0.0


def cpu_s(pid: int) -> float:
    """User and system CPU seconds a process has used, all its threads (0 if it is gone)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return 0.0
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")  # utime, stime


def stop_process(proc: subprocess.Popen[bytes], *, timeout_s: float) -> None:
    """SIGTERM, as ``objectworld up`` expects to be stopped; SIGKILL if it has not exited
    within ``timeout_s``."""
    proc.send_signal(signal.SIGTERM)
    try:
        proc.wait(timeout_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


@contextmanager
def running_service(
    *,
    workers: int = 2,
    worker_jobs: int | None = None,
    extra_env: dict[str, str] | None = None,
    keep: bool = False,
) -> Iterator[RunningService]:
    """``objectworld up`` in a temporary data dir; stopped (SIGTERM) and removed at the end."""
    data_dir = Path(tempfile.mkdtemp(prefix="objectworld-bench-"))
    port = free_port()
    admin_key = secrets.token_urlsafe(24)
    env = dict(os.environ, OBJECTWORLD_ADMIN_KEY=admin_key, OBJECTWORLD_MONGODB_URI="")
    env.update(extra_env or {})
    cmd = [
        sys.executable,
        "-m",
        "cli",
        "--data-dir",
        str(data_dir),
        "up",
        "--port",
        str(port),
        "--workers",
        str(workers),
        *(["--worker-jobs", str(worker_jobs)] if worker_jobs else []),
    ]
    log = open(data_dir / "service.log", "wb")  # noqa: SIM115 - closed below
    proc = subprocess.Popen(cmd, env=env, stdout=log, stderr=subprocess.STDOUT)
    url = f"http://127.0.0.1:{port}"
    try:
        with Client(url, admin_key) as client:
            client.wait_ready(timeout_s=120)
        yield RunningService(url, admin_key, proc, data_dir)
    finally:
        stop_process(proc, timeout_s=120)
        log.close()
        if not keep:
            shutil.rmtree(data_dir, ignore_errors=True)
