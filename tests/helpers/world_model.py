"""A world model built from uploads by worker processes, and compared up to the numbering
of its ids (the worker-count and chaos tests)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

from service.settings import Settings
from sim.robot import Upload
from tests.helpers.app import make_harness

ROOT = Path(__file__).resolve().parents[2]


def build(wire_uri: str, db: Any, uploads: list[Upload], workers: int, jobs: int = 1) -> None:
    """Post ``uploads`` and process them with ``workers`` worker processes of ``jobs``
    slots each, started together once every frame is queued."""
    settings = Settings(environment="test", retry_base_delay_s=0.0)
    harness = make_harness(db, settings)
    with harness.http:
        for item in uploads:
            r = harness.http.post(
                "/v1/frames",
                headers=harness.headers("robot"),
                files={
                    "meta": (None, json.dumps(item.meta), "application/json"),
                    "color": ("c.png", item.color_png, "image/png"),
                    "depth": ("d.png", item.depth_png, "image/png"),
                },
            )
            assert r.status_code == 202, r.text
    env = dict(os.environ, OBJECTWORLD_MONGODB_URI=wire_uri, OBJECTWORLD_DATABASE=db.name)
    command = [sys.executable, "-m", "cli", "worker", "--idle-exit", "--jobs", str(jobs)]
    procs = [subprocess.Popen(command, env=env, cwd=ROOT) for _ in range(workers)]
    for proc in procs:
        assert proc.wait(600) == 0
    states = {d["state"] for d in db["frames"].find({}, {"state": 1})}
    assert states == {"processed"}, states


def world_model(db: Any) -> dict[str, Any]:
    """Segments grouped by instance and instances by class, ids replaced by the order in
    which their first segment comes (segment ids are the frame's id and an index)."""
    segments = sorted(db["segments"].find({}, {"instance_id": 1}), key=lambda d: d["_id"])
    instances = {d["_id"]: d for d in db["instances"].find({"alias_of": 0})}  # 0: live
    assert segments and instances

    def resolve(kind: str, ident: int | None) -> int | None:
        """The live id an id was merged into (``alias_of`` chains)."""
        for _ in range(1000):
            doc = db[kind].find_one({"_id": ident}) if ident else None
            if doc is None or not doc.get("alias_of"):
                return ident if doc is not None else None
            ident = int(doc["alias_of"])
        raise AssertionError(f"alias cycle in {kind}")

    by_instance: dict[int, list[str]] = {}
    for s in segments:
        iid = resolve("instances", s.get("instance_id"))
        by_instance.setdefault(iid if iid is not None else -1, []).append(s["_id"])
    groups = sorted(by_instance.items(), key=lambda kv: kv[1][0])
    renumber = {iid: n for n, (iid, _) in enumerate(groups)}
    by_class: dict[int, list[int]] = {}
    for iid, _ in groups:
        if iid in instances:
            cid = resolve("classes", instances[iid].get("class_id"))
            by_class.setdefault(cid if cid is not None else -1, []).append(renumber[iid])
    planes = sorted(d["_id"] for d in db["planes"].find({}, {"_id": 1}))
    return {
        "instances": [members for _, members in groups],
        "classes": sorted(sorted(m) for m in by_class.values()),
        "planes": len(planes),
    }
