"""Chaos (issue 22): while frames are posted over a minute, each child of ``objectworld up``
(the API, the worker, the scheduler and the embedded database) is SIGKILLed once, at a
random moment. The supervisor restarts each one; the robot re-posts what was not answered
(idempotent on its frame ids). Once the service is idle again, every frame is processed
and the world model equals that of an undisturbed run on the same frames (one worker, so
the frames' order is fixed), up to the numbering of ids."""

from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import httpx
import pymongo
import pytest

from api.client import ApiError, Client
from bench.runner import stop_process
from service.embedded import free_port
from sim.robot import Upload, render_uploads
from sim.world import load_world
from tests.helpers.processes import children_of
from tests.helpers.world_model import ROOT, build, world_model

ADMIN_KEY = "chaos-admin-key-0123456789"
#: the frames are spread over this long, and every kill falls inside it
POSTING_S = 60.0
CHILDREN = ("api", "worker", "scheduler", "database")

pytestmark = pytest.mark.slow


def _post_until_answered(client: Client, item: Upload, deadline: float) -> None:
    """POST until the service answers 202: a killed API or database is a connection error
    or a 503 for a few seconds, and a repeated POST of the same frame is idempotent."""
    while True:
        try:
            client.post_frame(item.meta, item.color_png, item.depth_png)
            return
        except (httpx.TransportError, ApiError) as exc:
            status = getattr(exc, "status", None)
            if status is not None and status < 500:
                raise
            assert time.monotonic() < deadline, f"frame {item.meta['frame_id']}: {exc}"
            time.sleep(0.5)


class Killer(threading.Thread):
    """SIGKILLs each child once at its moment (seconds after ``start``)."""

    def __init__(self, up_pid: int, data_dir: Path, moments: dict[str, float]) -> None:
        super().__init__(daemon=True)
        self.up_pid, self.data_dir, self.moments = up_pid, data_dir, moments
        self.killed: dict[str, int] = {}
        self.t0 = time.monotonic()

    def _pid(self, name: str) -> int | None:
        if name == "database":
            return int(json.loads((self.data_dir / "embedded.json").read_text())["pid"])
        return children_of(self.up_pid).get(name)

    def run(self) -> None:
        for name, at in sorted(self.moments.items(), key=lambda kv: kv[1]):
            time.sleep(max(0.0, self.t0 + at - time.monotonic()))
            for _ in range(100):  # the child may be restarting after an earlier kill
                pid = self._pid(name)
                if pid:
                    os.kill(pid, signal.SIGKILL)
                    self.killed[name] = pid
                    break
                time.sleep(0.1)


def test_killing_each_child_of_up_once_changes_nothing_in_the_end(
    tmp_path, wire_uri, wire_client
):
    uploads = list(render_uploads(load_world("tiny")))
    reference_db = wire_client[f"t_chaos_reference_{os.getpid()}"]
    wire_client.drop_database(reference_db.name)
    try:
        build(wire_uri, reference_db, uploads, workers=1)
        expected = world_model(reference_db)
    finally:
        wire_client.drop_database(reference_db.name)

    # OBJECTWORLD_CHAOS_SEED=N reruns the kill moments a failure printed
    seed = int(os.environ.get("OBJECTWORLD_CHAOS_SEED") or random.randrange(10**6))
    rng = random.Random(seed)
    moments = {name: rng.uniform(3.0, POSTING_S - 3.0) for name in CHILDREN}
    data_dir, port = tmp_path / "data", free_port()
    env = dict(os.environ, OBJECTWORLD_ADMIN_KEY=ADMIN_KEY, OBJECTWORLD_MONGODB_URI="",
               OBJECTWORLD_JOB_LEASE_S="4", OBJECTWORLD_HEARTBEAT_INTERVAL_S="1")  # fmt: skip
    up = subprocess.Popen(
        [sys.executable, "-m", "cli", "--data-dir", str(data_dir), "up", "--port", str(port),
         "--workers", "1"],
        env=env, cwd=ROOT,
    )  # fmt: skip
    url = f"http://127.0.0.1:{port}"
    try:
        with Client(url, ADMIN_KEY) as client:
            client.wait_ready(timeout_s=60)
            killer = Killer(up.pid, data_dir, moments)
            killer.start()
            for n, item in enumerate(uploads):
                time.sleep(max(0.0, killer.t0 + n * POSTING_S / len(uploads) - time.monotonic()))
                _post_until_answered(client, item, time.monotonic() + 60)
            killer.join(POSTING_S + 30)
            assert set(killer.killed) == set(CHILDREN), (seed, killer.killed)
            print(f"chaos seed {seed}: kills at", {k: round(v, 1) for k, v in moments.items()})
            client.wait_ready(timeout_s=60)
            client.wait_idle(timeout_s=180)
            states = {fr.state.value for fr in client.list_frames()}
            assert states == {"processed"}, (seed, states)
        uri = json.loads((data_dir / "embedded.json").read_text())["uri"]
        db = pymongo.MongoClient(uri)["objectworld"]
        try:
            got = world_model(db)
        finally:
            db.client.close()
        assert got == expected, f"seed {seed}, kills at {moments}"
        for name, pid in killer.killed.items():  # each came back as another process
            # the supervisor records a restarted database once it answers a ping, which
            # can be a moment after the test's own reads have reached it
            deadline = time.monotonic() + 30
            while killer._pid(name) in (None, pid) and time.monotonic() < deadline:
                time.sleep(0.1)
            now = killer._pid(name)
            assert now and now != pid, name
    finally:
        stop_process(up, timeout_s=60)
