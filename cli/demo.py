"""``objectworld demo`` (``make demo``): the main job end to end on the embedded database.

Starts ``objectworld up`` on a fresh data dir, lets the simulated robot patrol the ``tiny``
world through the HTTP API (two sessions, one table, six objects in three classes), waits
for the workers, then prints the discovered classes and instances and a last-seen answer,
and stops the service."""

from __future__ import annotations

import os
import secrets
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from api.client import Client
from bench.runner import stop_process
from cli.tools import last_seen_sentence
from service.embedded import free_port
from service.settings import Settings
from sim.patrol import plan_views
from sim.robot import patrol
from sim.scenario import build_scenario
from sim.world import load_world

WORLD = "tiny"


def _table_region(world) -> list[list[float]]:  # noqa: ANN001
    f = world.furniture[0]
    w, d = f.width / 2, f.depth / 2
    return [[f.x - w, f.y - d], [f.x + w, f.y - d], [f.x + w, f.y + d], [f.x - w, f.y + d]]


def run_demo(settings: Settings, *, keep_data: bool = False, port: int = 0) -> int:
    data_dir = Path(tempfile.mkdtemp(prefix="objectworld-demo-"))
    port = port or free_port()
    admin_key = secrets.token_urlsafe(24)
    env = dict(os.environ, OBJECTWORLD_ADMIN_KEY=admin_key, OBJECTWORLD_MONGODB_URI="")
    cmd = [sys.executable, "-m", "cli", "--data-dir", str(data_dir), "up",
           "--port", str(port), "--workers", "2"]  # fmt: skip
    print(f"starting: objectworld up (embedded database in {data_dir}, port {port})", flush=True)
    log = open(data_dir / "service.log", "wb")  # noqa: SIM115 - closed below
    service = subprocess.Popen(cmd, env=env, stdout=log, stderr=subprocess.STDOUT)
    url = f"http://127.0.0.1:{port}"
    world = load_world(WORLD)
    try:
        with Client(url, admin_key) as admin:
            admin.wait_ready(timeout_s=120)
            admin.put_region(WORLD, "lab-table", _table_region(world))
            robot_key = admin.create_key("robot", name="demo robot").api_key
            total = len(plan_views(world))
            print(f"patrolling the {WORLD!r} world: {total} frames over {world.sessions} sessions")
            start = time.monotonic()
            jobs = []
            with Client(url, robot_key) as robot:
                for frame, accepted in patrol(world, robot, scenario=build_scenario(world)):
                    if accepted.job_id:  # else skipped near a keyframe (none in the patrol)
                        jobs.append(accepted.job_id)
                    print(f"  posted {accepted.frame_id} (session {frame.view.session}, "
                          f"stamp {frame.view.stamp:%Y-%m-%d %H:%M:%S})", flush=True)  # fmt: skip
            done = admin.wait_for_jobs(jobs, timeout_s=600)
            failed = [j for j in done if j.state.value != "done"]
            print(f"processed {len(done) - len(failed)} frames in "
                  f"{time.monotonic() - start:.1f} s ({len(failed)} failed)\n")  # fmt: skip
            classes = admin.list_classes()
            print(f"{'class':>5s}  {'instances':>9s}  {'sightings':>9s}  last seen")
            for c in classes:
                last = c.last_seen
                when = f"{last.stamp:%Y-%m-%d %H:%M:%S} in frame {last.frame_id}" if last else "-"
                print(f"{c.class_id:5d}  {c.instance_count:9d}  {c.sightings:9d}  {when}")
            print()
            print(f"{'instance':>8s}  {'class':>5s}  {'sightings':>9s}  position (m)")
            for i in admin.list_instances(map_id=WORLD):
                p = i.last_seen.position if i.last_seen else None
                where = f"({p.x:.2f}, {p.y:.2f}, {p.z:.2f})" if p else "-"
                print(f"{i.instance_id:8d}  {i.class_id or 0:5d}  {i.sightings:9d}  {where}")
            if classes:
                busiest = max(classes, key=lambda c: (c.instance_count, c.sightings))
                print("\n" + last_seen_sentence("class", busiest.class_id, admin))
        return 0 if not failed else 1
    finally:
        stop_process(service, timeout_s=60)
        log.close()
        print(f"\nservice stopped (exit {service.returncode})")
        if keep_data:
            print(f"data kept in {data_dir}")
        else:
            shutil.rmtree(data_dir, ignore_errors=True)
