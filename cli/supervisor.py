"""``objectworld up``: embedded database (if no URI), migrations, the API, N workers and one
scheduler as child processes; restarts a crashed child (handing back a dead worker's jobs)
and a dead embedded database (on its port); on Ctrl-C/SIGTERM stops the API and workers
first (workers finish or release their job), then the database. Queued jobs live in the
database, so nothing queued is lost."""

from __future__ import annotations

import logging
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from types import FrameType

from pymongo.errors import PyMongoError

from service.bootstrap import prepare_database
from service.db import connect
from service.embedded import EmbeddedMongo, _die_with_parent, discover
from service.errors import DatabaseUnavailable
from service.queue.manager import JobManager, worker_id_prefix
from service.settings import Settings

log = logging.getLogger(__name__)

#: A child that crashes is restarted after this delay, doubling up to RESTART_MAX_DELAY_S.
RESTART_DELAY_S = 1.0
RESTART_MAX_DELAY_S = 30.0
POLL_S = 0.5


@dataclass
class Child:
    name: str
    argv: list[str]
    process: subprocess.Popen[bytes] | None = None
    restarts: int = 0
    next_start: float = 0.0
    started_at: float = field(default=0.0)


class Supervisor:
    def __init__(self, settings: Settings, *, config_file: Path | None = None) -> None:
        self.settings = settings
        self.config_file = config_file
        self.stop = threading.Event()
        self.embedded: EmbeddedMongo | None = None
        self.uri = settings.mongodb_uri
        self.children: list[Child] = []

    def _handle(self, signum: int, _frame: FrameType | None) -> None:
        log.info("shutting down (signal %d)", signum, extra={"action": "signal"})
        self.stop.set()

    def run(self) -> int:
        signal.signal(signal.SIGINT, self._handle)
        signal.signal(signal.SIGTERM, self._handle)
        try:
            self._start_database()
            client = connect(self.uri, appname="objectworld-up")
            try:
                applied = prepare_database(client[self.settings.database], self.settings)
            finally:
                client.close()
            if applied:
                log.info("migrations applied: %s", ", ".join(applied))
            self._spawn_children()
            log.info(
                "objectworld is up: http://%s:%d (docs at /docs), %d worker(s), a scheduler, "
                "database %s",
                self.settings.host,
                self.settings.port,
                self.settings.workers,
                "embedded in " + str(self.settings.data_dir) if self.embedded else "external",
                extra={"action": "up"},
            )
            return self._watch()
        finally:
            self._stop_children()
            if self.embedded is not None:
                self.embedded.stop()

    def _start_database(self) -> None:
        if self.uri:
            return
        if discover(self.settings.data_dir):
            raise DatabaseUnavailable(
                f"objectworld is already running on {self.settings.data_dir}; stop it first"
            )
        self.embedded = EmbeddedMongo(self.settings.data_dir)
        self.uri = self.embedded.start()

    def _child_env(self) -> dict[str, str]:
        env = dict(os.environ)
        env["OBJECTWORLD_MONGODB_URI"] = self.uri
        files = self.settings.blob_files_dir
        if files is not None:
            # the embedded database keeps binaries as base64 JSON text: images are files
            # beside it in the data dir, shared by every child on this machine
            env["OBJECTWORLD_BLOB_DIR"] = str(files.resolve())
        if self.config_file is not None:
            env["OBJECTWORLD_CONFIG"] = str(self.config_file)
        return env

    def _spawn_children(self) -> None:
        base = [sys.executable, "-m", "cli"]
        s = self.settings
        self.children = [Child("api", [*base, "api", "--host", s.host, "--port", str(s.port)])]
        worker = [*base, "worker", "--jobs", str(s.worker_jobs)]
        self.children += [Child(f"worker-{i}", worker) for i in range(s.workers)]
        self.children.append(Child("scheduler", [*base, "scheduler"]))
        for child in self.children:
            self._start(child)

    def _start(self, child: Child) -> None:
        child.process = subprocess.Popen(
            child.argv, env=self._child_env(), preexec_fn=_die_with_parent
        )
        child.started_at = time.monotonic()
        log.info("started %s (pid %d)", child.name, child.process.pid)

    def _watch(self) -> int:
        db_restarts, db_next = 0, 0.0
        while not self.stop.wait(POLL_S):
            now = time.monotonic()
            if self.embedded is not None and (
                self.embedded.process is None or self.embedded.process.poll() is not None
            ):
                # restart it on its port, with backoff; the API answers 503 meanwhile and
                # the API's, workers' and scheduler's clients reconnect by themselves
                if now >= db_next:
                    log.error("embedded database exited; restarting", extra={"action": "db_died"})
                    if self.embedded.restart():
                        db_restarts = 0
                    else:
                        db_next = now + min(RESTART_DELAY_S * 2**db_restarts, RESTART_MAX_DELAY_S)
                        db_restarts += 1
                continue
            for child in self.children:
                proc = child.process
                if proc is not None and proc.poll() is None:
                    continue
                if proc is not None:
                    log.error("%s exited with %s; restarting", child.name, proc.returncode)
                    if child.name.startswith("worker"):
                        self._hand_back(proc.pid)
                    if now - child.started_at > 60:
                        child.restarts = 0  # it ran for a while: not a crash loop
                    delay = min(RESTART_DELAY_S * 2**child.restarts, RESTART_MAX_DELAY_S)
                    child.restarts += 1
                    child.next_start = now + delay
                    child.process = None
                if now >= child.next_start:
                    self._start(child)
        return 0

    def _hand_back(self, pid: int) -> None:
        """Re-queue the jobs a worker process that died held, now: it cannot finish or
        release them, and their lease would run for up to ``job_lease_s`` more."""
        try:
            client = connect(self.uri, appname="objectworld-up")
        except DatabaseUnavailable:
            return  # the leases expire by themselves
        try:
            jobs = JobManager(client[self.settings.database])
            if jobs.expire_leases(worker_id_prefix(socket.gethostname(), pid)):
                for job in jobs.recover_stalled():
                    log.warning("job %s of the dead worker (pid %d) handed back", job.id, pid,
                                extra={"action": "hand_back", "job_id": job.id})  # fmt: skip
        except PyMongoError:
            log.exception("could not hand back the dead worker's jobs")
        finally:
            client.close()

    def _stop_children(self) -> None:
        """API first (no new frames), then workers; SIGKILL after the grace period."""
        running = [c for c in self.children if c.process and c.process.poll() is None]
        for child in running:
            assert child.process is not None
            child.process.send_signal(signal.SIGTERM)
        deadline = time.monotonic() + self.settings.shutdown_grace_s
        for child in running:
            assert child.process is not None
            try:
                child.process.wait(max(deadline - time.monotonic(), 0.1))
            except subprocess.TimeoutExpired:
                log.warning("%s did not stop in time; killing", child.name)
                child.process.kill()
                child.process.wait()
        self.children = []
