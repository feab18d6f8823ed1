"""The embedded database: the ``nx-27017`` MongoDB wire-protocol server as a child process.

With no ``OBJECTWORLD_MONGODB_URI`` the service starts nx-27017 (SQLite storage under the
data dir) on a free loopback port and talks to it with ordinary pymongo, so the same code
runs in the demo, the tests and production. One server owns a data dir at a time (a file
lock); other commands find it through ``embedded.json`` and connect to it instead.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import logging
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import IO, Any

import pymongo
from pymongo.errors import PyMongoError

from service.errors import DatabaseUnavailable

log = logging.getLogger(__name__)

STARTUP_TIMEOUT_S = 30.0
STOP_TIMEOUT_S = 10.0
PING_TIMEOUT_MS = 500
STATE_FILE = "embedded.json"
LOCK_FILE = "embedded.lock"


def free_port(host: str = "127.0.0.1") -> int:
    """A port that was free a moment ago (the server binds it right after)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind((host, 0))
        return int(sock.getsockname()[1])


def ping(uri: str, timeout_ms: int = PING_TIMEOUT_MS) -> bool:
    """True when a MongoDB-speaking server answers ``ping`` at ``uri``."""
    client: pymongo.MongoClient[Any] = pymongo.MongoClient(
        uri, serverSelectionTimeoutMS=timeout_ms, connectTimeoutMS=timeout_ms
    )
    try:
        client.admin.command("ping")
        return True
    except PyMongoError:
        return False
    finally:
        client.close()


def _die_with_parent() -> None:
    """Child pre-exec: get SIGTERM when the launching process dies (Linux), own session."""
    os.setsid()  # Ctrl-C in the terminal must not reach the database before the workers stop
    with contextlib.suppress(Exception):
        import ctypes

        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        libc.prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG


def discover(data_dir: Path) -> str | None:
    """URI of an embedded server already serving ``data_dir``, or None."""
    state = Path(data_dir) / STATE_FILE
    try:
        info = json.loads(state.read_text())
    except (OSError, ValueError):
        return None
    uri = info.get("uri")
    if not uri or not _pid_alive(int(info.get("pid", 0))):
        return None
    return uri if ping(uri) else None


def _pid_alive(pid: int) -> bool:
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


class EmbeddedMongo:
    """Start/stop one nx-27017 server for a data dir; a context manager.

    Parameters
    ----------
    data_dir:
        Directory for the SQLite files (``db/``), the log and the state file.
    host, port:
        Where to listen; port 0 picks a free loopback port.
    """

    def __init__(self, data_dir: Path, *, host: str = "127.0.0.1", port: int = 0) -> None:
        self.data_dir = Path(data_dir).resolve()
        self.host = host
        self.port = port
        self.process: subprocess.Popen[bytes] | None = None
        self._lock: IO[str] | None = None
        self.uri = ""

    def start(self, timeout_s: float = STARTUP_TIMEOUT_S) -> str:
        """Start the server and wait until it answers ``ping``; returns its URI."""
        self.data_dir.mkdir(parents=True, exist_ok=True)
        (self.data_dir / "db").mkdir(exist_ok=True)
        self._acquire_lock()
        try:
            for _ in range(3):  # the free port may be taken between choosing and binding
                port = self.port or free_port(self.host)
                if self._spawn(port, timeout_s):
                    break
            else:
                raise DatabaseUnavailable(
                    f"embedded database did not start; see {self.data_dir / 'nx-27017.log'}"
                )
        except BaseException:
            self._release_lock()
            raise
        (self.data_dir / STATE_FILE).write_text(
            json.dumps({"uri": self.uri, "pid": self.process.pid if self.process else 0})
        )
        log.info("embedded database up", extra={"action": "db_start", "uri": self.uri})
        return self.uri

    def _spawn(self, port: int, timeout_s: float) -> bool:
        cmd = [
            sys.executable,
            "-m",
            "nx_27017.nx_27017",
            "--data-dir",
            str(self.data_dir / "db"),
            "--host",
            self.host,
            "--port",
            str(port),
            "--log-file",
            str(self.data_dir / "nx-27017.log"),
            "--pid-file",
            str(self.data_dir / "nx-27017.pid"),
        ]
        out = open(self.data_dir / "nx-27017.out", "ab")  # noqa: SIM115 - owned by the child
        self.process = subprocess.Popen(
            cmd,
            stdout=out,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            preexec_fn=_die_with_parent,
        )
        out.close()
        uri = f"mongodb://{self.host}:{port}/"
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self.process.poll() is not None:
                return False
            if ping(uri, timeout_ms=300):
                self.uri = uri
                return True
            time.sleep(0.1)
        self._terminate()
        return False

    def restart(self, timeout_s: float = STARTUP_TIMEOUT_S) -> bool:
        """Start the server again on the port it had, keeping the data dir's lock, so that
        its clients reconnect by themselves; False if it did not come up."""
        self._terminate()
        port = int(self.uri.rstrip("/").rsplit(":", 1)[1])
        if not self._spawn(port, timeout_s):
            return False
        (self.data_dir / STATE_FILE).write_text(
            json.dumps({"uri": self.uri, "pid": self.process.pid if self.process else 0})
        )
        log.warning("embedded database restarted", extra={"action": "db_restart", "uri": self.uri})
        return True

    def stop(self) -> None:
        """Stop the server (SIGTERM, then SIGKILL after STOP_TIMEOUT_S) and free the lock."""
        self._terminate()
        with contextlib.suppress(OSError):
            (self.data_dir / STATE_FILE).unlink()
        self._release_lock()
        log.info("embedded database stopped", extra={"action": "db_stop"})

    def _terminate(self) -> None:
        proc, self.process = self.process, None
        if proc is None or proc.poll() is not None:
            return
        proc.terminate()
        try:
            proc.wait(STOP_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()

    def _acquire_lock(self) -> None:
        lock = open(self.data_dir / LOCK_FILE, "a+")  # noqa: SIM115 - held until stop()
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError as exc:
            lock.close()
            raise DatabaseUnavailable(
                f"another process owns the embedded database in {self.data_dir}"
            ) from exc
        self._lock = lock

    def _release_lock(self) -> None:
        if self._lock is not None:
            fcntl.flock(self._lock, fcntl.LOCK_UN)
            self._lock.close()
            self._lock = None

    def __enter__(self) -> EmbeddedMongo:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()
