"""``objectworld up`` as a user runs it: ingest through HTTP, processing by worker processes,
Ctrl-C/SIGTERM without losing queued jobs, restart with all data, a killed worker replaced,
a killed database restarted."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pymongo
import pytest

from api.client import Client
from service.embedded import discover, free_port
from tests.helpers import frames as f

ADMIN_KEY = "e2e-admin-key-0123456789"
ROOT = Path(__file__).resolve().parents[2]


class Up:
    def __init__(self, data_dir: Path, port: int) -> None:
        self.data_dir, self.port = data_dir, port
        self.url = f"http://127.0.0.1:{port}"
        self.proc: subprocess.Popen[bytes] | None = None

    def start(self, workers: int = 2) -> None:
        env = dict(
            os.environ,
            OBJECTWORLD_ADMIN_KEY=ADMIN_KEY,
            OBJECTWORLD_MONGODB_URI="",
            OBJECTWORLD_JOB_LEASE_S="4",
            OBJECTWORLD_HEARTBEAT_INTERVAL_S="1",
        )
        self.proc = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "cli",
                "--data-dir",
                str(self.data_dir),
                "up",
                "--port",
                str(self.port),
                "--workers",
                str(workers),
            ],
            env=env,
            cwd=ROOT,
        )
        with Client(self.url, ADMIN_KEY) as client:
            client.wait_ready(timeout_s=60)

    def stop(self, sig: int = signal.SIGTERM) -> int:
        assert self.proc is not None
        self.proc.send_signal(sig)
        code = self.proc.wait(60)
        self.proc = None
        return code


@pytest.fixture
def up(tmp_path):
    service = Up(tmp_path / "data", free_port())
    yield service
    if service.proc is not None and service.proc.poll() is None:
        service.proc.kill()
        service.proc.wait()


def _post(client: Client, n: int, offset: int = 0) -> list[str]:
    return [
        client.post_frame(
            f.meta(frame_id=f"e{offset + i}"), f.color_png(seed=i), f.depth_png()
        ).job_id
        for i in range(n)
    ]


def test_up_ingest_stop_restart(up):
    up.start()
    with Client(up.url, ADMIN_KEY) as admin:
        robot_key = admin.create_key("robot", name="e2e").api_key
        with Client(up.url, robot_key) as robot:
            first = _post(robot, 4)
        jobs = admin.wait_for_jobs(first, timeout_s=60)
        assert {j.state.value for j in jobs} == {"done"}
        assert admin.get_frame("e0").summary.point_count == f.WIDTH * f.HEIGHT
        with Client(up.url, robot_key) as robot:
            _post(robot, 30, offset=100)  # a burst: some still queued at the stop
    assert up.stop(signal.SIGINT) == 0  # Ctrl-C
    assert discover(up.data_dir) is None  # the embedded database stopped too

    up.start()
    with Client(up.url, ADMIN_KEY) as admin:
        admin.wait_idle(timeout_s=90)
        frames = admin.list_frames()
        assert len(frames) == 34  # every frame survived the restart
        assert {fr.state.value for fr in frames} == {"processed"}  # and no queued job was lost
        assert len(admin.list_jobs(state="done", kind="process_frame")) == 34
        assert admin.get_frame_color("e1") == f.color_png(seed=1)
    assert up.stop() == 0


def test_killed_worker_process_is_replaced(up):
    up.start(workers=1)
    uri = discover(up.data_dir)
    db = pymongo.MongoClient(uri)["objectworld"]
    deadline = time.monotonic() + 30
    while not (workers := list(db["workers"].find())):
        assert time.monotonic() < deadline
        time.sleep(0.1)
    # a job the worker holds when it dies (a kind no worker runs, so it stays queued after)
    now = time.time()
    db["jobs"].insert_one({
        "_id": "j_held", "kind": "held-by-the-dead", "state": "running", "params": {},
        "priority": 0, "attempts": 1, "max_attempts": 5, "created_at": now,
        "updated_at": now, "run_at": now, "lease_owner": workers[0]["_id"],
        "lease_expires_at": now + 600, "errors": [],
    })  # fmt: skip
    os.kill(int(workers[0]["pid"]), signal.SIGKILL)
    deadline = time.monotonic() + 30
    while not any(w["pid"] != workers[0]["pid"] for w in db["workers"].find()):
        assert time.monotonic() < deadline, "the supervisor did not restart the worker"
        time.sleep(0.2)
    deadline = time.monotonic() + 30  # the lease had ten minutes to run
    while db["jobs"].find_one({"_id": "j_held"})["state"] != "queued":
        assert time.monotonic() < deadline, "the dead worker's job was not handed back"
        time.sleep(0.2)
    with Client(up.url, ADMIN_KEY) as admin:
        jobs = admin.wait_for_jobs(_post(admin, 2), timeout_s=60)
        assert {j.state.value for j in jobs} == {"done"}
    db.client.close()
    assert up.stop() == 0


def test_the_embedded_database_is_restarted_and_the_service_goes_on(up):
    up.start(workers=1)
    with Client(up.url, ADMIN_KEY) as admin:
        first = admin.wait_for_jobs(_post(admin, 1), timeout_s=60)
        assert first[0].state.value == "done"
        state = json.loads((up.data_dir / "embedded.json").read_text())
        os.kill(int(state["pid"]), signal.SIGKILL)  # the database dies under the service
        deadline = time.monotonic() + 60
        while json.loads((up.data_dir / "embedded.json").read_text())["pid"] == state["pid"]:
            assert time.monotonic() < deadline, "the supervisor did not restart the database"
            time.sleep(0.2)
        assert json.loads((up.data_dir / "embedded.json").read_text())["uri"] == state["uri"]
        admin.wait_ready(timeout_s=60)  # the API reconnected by itself
        jobs = admin.wait_for_jobs(_post(admin, 2, offset=10), timeout_s=120)
        assert {j.state.value for j in jobs} == {"done"}  # and so did the worker
        assert len(admin.list_frames()) == 3  # nothing stored before was lost
    assert up.stop() == 0


def test_scheduler_in_up_fires_reclusters_and_the_cli_follows_one(up):
    from tests.helpers.scenes import BOX, render, table_world
    from tests.helpers.scenes import frame_parts as parts

    up.start(workers=1)
    shot = render(table_world({"box": BOX}), {1: (0, 2.4, 2.0, 0.0)}, eye=(3.4, 2.8, 1.45))
    p = parts(shot, "box-0")
    meta, files = p["data"]["meta"], p["files"]
    with Client(up.url, ADMIN_KEY) as admin:
        accepted = admin.post_frame(json.loads(meta), files["color"][1], files["depth"][1])
        assert admin.wait_for_jobs([accepted.job_id], timeout_s=60)[0].state.value == "done"
        schedule = admin.create_schedule(name="often", kind="recluster",
                                         params={"map_id": "scene"}, interval_s=1)  # fmt: skip
        deadline = time.monotonic() + 60
        while not [c for c in admin.list_clusterings("scene") if c.state.value == "ready"]:
            assert time.monotonic() < deadline, "the scheduler of `up` fired nothing"
            time.sleep(0.5)
        admin.update_schedule(schedule.schedule_id, enabled=False)
        fired = admin.list_schedules()[0]
        assert fired.runs >= 1 and fired.last_job_id
    cli = subprocess.run(
        [sys.executable, "-m", "cli", "recluster", "--map", "scene", "--wait",
         "--url", up.url],
        env=dict(os.environ, OBJECTWORLD_API_KEY=ADMIN_KEY), cwd=ROOT, capture_output=True,
        text=True, timeout=120,
    )  # fmt: skip
    assert cli.returncode == 0, cli.stderr
    assert "(graph, ready): 1 segments -> 1 instances, 1 classes" in cli.stdout
    assert "100%" in cli.stderr  # the progress bar reached the end
    assert up.stop() == 0


def _png_bomb(width: int, height: int) -> bytes:
    """A real 8-bit RGB PNG of zeros, width x height, built row by row (a few hundred KB
    that would decode to width * height * 3 bytes)."""
    import struct
    import zlib

    def chunk(kind: bytes, body: bytes) -> bytes:
        crc = zlib.crc32(kind + body) & 0xFFFFFFFF
        return struct.pack(">I", len(body)) + kind + body + struct.pack(">I", crc)

    pack = zlib.compressobj(9)
    row = b"\x00" * (1 + 3 * width)  # filter byte, then the pixels
    data = b"".join(pack.compress(row) for _ in range(height)) + pack.flush()
    header = struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", header) + chunk(b"IDAT", data) + chunk(
        b"IEND", b""
    )


def test_decompression_bombs_are_refused_before_decoding_in_bounded_memory(up):
    """Issue 22: concurrent bombs (PNGs of 8192 x 8192 that decode to 192 MiB each, JPEGs
    claiming 16000 x 16000) are 422s naming the part, and the API's memory does not grow
    by 100 MiB."""
    from concurrent.futures import ThreadPoolExecutor

    from tests.helpers.processes import children_of, rss_bytes

    up.start(workers=1)
    assert up.proc is not None
    api_pid = children_of(up.proc.pid)["api"]
    png = _png_bomb(8192, 8192)
    from tests.api.test_ingest_validation import _jpeg_claiming

    jpeg = _jpeg_claiming(16000, 16000)
    assert len(png) < 1_000_000
    before = rss_bytes(api_pid)

    def post(color: bytes) -> tuple[int, str | None]:
        with Client(up.url, ADMIN_KEY) as client:
            r = client._http.post("/v1/frames", **f.multipart(f.meta(), color, f.depth_png()))
            return r.status_code, r.json()["error"]["field"]

    with ThreadPoolExecutor(8) as pool:
        answers = list(pool.map(post, [png, jpeg] * 8))
    assert set(answers) == {(422, "color")}, answers
    grown = rss_bytes(api_pid) - before
    print(f"API RSS {before / 2**20:.0f} MiB, +{grown / 2**20:.1f} MiB after 16 bombs")
    assert grown < 100 * 2**20, f"the API grew by {grown / 2**20:.0f} MiB"
    assert up.stop() == 0
