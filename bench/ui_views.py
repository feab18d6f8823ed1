"""``make bench-ui``: the server answer of each operator-page view with 100,000 segments.

1. ``objectworld up`` (one worker), both sessions of ``tiny`` patrolled: the real segments,
   instances and classes, and the templates of the fill.
2. The map filled with copies of those segments at other places to N segments, as a patrol
   would see them (``PatrolFiller``: ``--objects`` objects, one instance and one class
   each, every round seeing each once; 500 objects: 200 sightings each), five segments a
   frame, each frame stored as a real one (a copy of one of tiny's, depth grid included).
3. Each view's requests, as ``api/ui/app.js`` makes them when the view opens (JSON only;
   the crops are timed apart), one after the other over HTTP: the view's time is their sum
   (the page sends some of them at once, so this is an upper bound). Median and p95 of
   ``--runs`` rounds; the issue's target is 300 ms a view.
"""

from __future__ import annotations

import argparse
import json
import random
import statistics
import time
from collections.abc import Callable
from typing import Any

import pymongo

from api.client import Client
from bench.runner import running_service
from bench.scale import MAP, OBJECT_SPACING_M, Filler, _post_session
from service.embedded import discover

TARGET_MS = 300.0


class PatrolFiller(Filler):
    """Fills as a patrolling robot would: each round sees every filler object once, so an
    object's sightings spread over the whole fill (``Filler`` puts one object's 20
    sightings in 20 consecutive seconds) and a time in the middle finds most objects seen
    both before and after it."""

    def __init__(self, db: Any, objects: int, segments_per_frame: int = 5) -> None:
        super().__init__(db)
        self.objects = objects
        self.per_frame = segments_per_frame
        self.frame_templates = list(db["frames"].find({"map_id": MAP}))

    def fill(self, target: int, *, with_descriptors: bool = False, batch: int = 2000) -> None:
        start = min(d["stamp"] for d in self.templates) - (target - self.count) - 3600.0
        seen: dict[int, list[dict[str, Any]]] = {}
        n = 0
        while self.count < target:
            segs, frames = [], []
            for _ in range(min(batch, target - self.count)):
                t = random.choice(self.templates)
                k = n % self.objects
                gx, gy = k % 100, k // 100
                shift = {"x": (gx + 10) * OBJECT_SPACING_M, "y": (gy + 10) * OBJECT_SPACING_M}
                iid = self.next_id + k
                frame_id = f"fill-{n // self.per_frame}"  # a frame sees a few objects
                sid = f"{frame_id}:{n % self.per_frame}"
                if n % self.per_frame == 0:  # a frame as stored, depth grid included
                    f = random.choice(self.frame_templates)
                    frames.append({**f, "_id": frame_id, "client_frame_id": frame_id,
                                   "stamp": start + n, "job_id": f"j_{frame_id}"})  # fmt: skip
                doc = {**t, "_id": sid, "frame_id": frame_id, "instance_id": iid,
                       "class_id": iid, "stamp": start + n, "cells": [],
                       "centroid": {**t["centroid"], "x": t["centroid"]["x"] + shift["x"],
                                    "y": t["centroid"]["y"] + shift["y"]}}  # fmt: skip
                segs.append(doc)
                sighting = {"stamp": doc["stamp"], "map_id": MAP, "position": doc["centroid"],
                            "plane_id": doc["plane_id"], "frame_id": doc["frame_id"],
                            "segment_id": sid, "instance_id": iid}  # fmt: skip
                ends = seen.setdefault(iid, [sighting, sighting, 0])
                ends[1] = sighting
                ends[2] += 1
                n += 1
                self.count += 1
            self.db["segments"].insert_many(segs, ordered=False)
            if frames:
                self.db["frames"].insert_many(frames, ordered=False)
        docs = [{"_id": iid, "seq": iid, "alias_of": 0, "sightings": c, "first_seen": a,
                 "last_seen": b, "created_at": time.time()}
                for iid, (a, b, c) in seen.items()]  # fmt: skip
        self.db["instances"].insert_many([{**d, "map_id": MAP, "class_id": d["_id"]} for d in docs])
        self.db["classes"].insert_many(docs)


def _views(client: Client, db: Any) -> dict[str, Callable[[], list[str]]]:
    """Each view: a function that picks its subject and returns the paths it requests."""
    ends = [db["segments"].find_one({}, {"stamp": 1}, sort=[("stamp", k)]) for k in (1, -1)]
    first, last = (float(d["stamp"]) for d in ends if d)  # the fill's sightings, then tiny's
    classes = [int(d["_id"]) for d in db["classes"].find({"alias_of": 0}, {"_id": 1})]
    instances = [int(d["_id"]) for d in db["instances"].find({"alias_of": 0}, {"_id": 1})]
    sightings = [(d["_id"], d["frame_id"]) for d in db["segments"].aggregate(
        [{"$match": {"map_id": MAP, "frame_id": {"$regex": "^t"}}}, {"$sample": {"size": 50}}]
    )]  # fmt: skip

    def classes_view() -> list[str]:
        return ["/v1/classes?limit=50"]

    def class_view() -> list[str]:
        c = random.choice(classes)
        return [f"/v1/classes/{c}", f"/v1/instances?class_id={c}&limit=200"]

    def instance_view() -> list[str]:
        i = random.choice(instances)
        return [f"/v1/instances/{i}", f"/v1/instances/{i}/history?limit=100"]

    def frame_view() -> list[str]:
        segment, frame = random.choice(sightings)
        return [f"/v1/segments/{segment}", f"/v1/frames/{frame}/color"]

    def map_view() -> list[str]:
        return [f"/v1/maps/{MAP}", f"/v1/maps/{MAP}/planes", f"/v1/maps/{MAP}/regions",
                f"/v1/maps/{MAP}/objects?at={last + 1:.3f}"]  # fmt: skip

    def slider() -> list[str]:
        return [f"/v1/maps/{MAP}/objects?at={random.uniform(first, last):.3f}"]

    def last_seen() -> list[str]:
        return [f"/v1/classes/{random.choice(classes)}/last-seen"]

    def changes() -> list[str]:  # the page's default window: the later half, at most a day
        start = max((first + last) / 2, last - 86400)
        return [f"/v1/maps/{MAP}/changes?from={start:.3f}&to={last + 1:.3f}"]

    def changes_hour() -> list[str]:  # an hour in the middle of the fill
        start = first + (last - first) / 3
        return [f"/v1/maps/{MAP}/changes?from={start:.3f}&to={start + 3600:.3f}"]

    def jobs() -> list[str]:
        return ["/v1/jobs/counts", "/v1/jobs?state=dead&limit=50",
                "/v1/frames?order=newest&limit=20", "/v1/clusterings?limit=20"]  # fmt: skip

    return {"classes": classes_view, "class": class_view, "instance": instance_view,
            "frame (image + mask)": frame_view, "map": map_view, "time slider": slider,
            "last seen": last_seen, "changes (default window)": changes,
            "changes (an hour)": changes_hour, "jobs and frames": jobs}  # fmt: skip


def _time_view(client: Client, paths: list[str]) -> tuple[float, int]:
    start = time.perf_counter()
    size = 0
    for path in paths:
        r = client.request("GET", path)
        size += len(r.content)
    return 1000 * (time.perf_counter() - start), size


def run(
    segments: int = 100_000, objects: int = 500, runs: int = 15, keep: bool = False
) -> dict[str, Any]:
    with running_service(workers=1, keep=keep) as service:
        with Client(service.url, service.admin_key, timeout_s=120) as admin:
            robot = Client(service.url, admin.create_key("robot").api_key)
            for session in (0, 1):
                admin.wait_for_jobs(_post_session(robot, session, f"t{session}"), timeout_s=600)
            robot.close()
            client: pymongo.MongoClient[dict[str, Any]] = pymongo.MongoClient(
                discover(service.data_dir)
            )
            db = client["objectworld"]
            t0 = time.monotonic()
            PatrolFiller(db, objects).fill(segments)
            result: dict[str, Any] = {
                "segments": db["segments"].estimated_document_count(),
                "instances": db["instances"].estimated_document_count(),
                "classes": db["classes"].estimated_document_count(),
                "fill_s": round(time.monotonic() - t0, 1),
                "views": {},
                **({"data_dir": str(service.data_dir)} if keep else {}),
            }
            for name, view in _views(admin, db).items():
                _time_view(admin, view())  # warm
                times, sizes = [], []
                for _ in range(runs):
                    ms, size = _time_view(admin, view())
                    times.append(ms)
                    sizes.append(size)
                times.sort()
                result["views"][name] = {
                    "median_ms": statistics.median(times),
                    "p95_ms": times[min(len(times) - 1, int(0.95 * len(times)))],
                    "bytes": int(statistics.median(sizes)),
                }
            client.close()
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--segments", type=int, default=100_000)
    parser.add_argument("--objects", type=int, default=500, help="filler objects (instances)")
    parser.add_argument("--runs", type=int, default=15)
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--keep", action="store_true", help="keep the data dir (printed)")
    args = parser.parse_args()
    r = run(args.segments, args.objects, args.runs, args.keep)
    if args.json:
        print(json.dumps(r, indent=1))
        return
    print(f"operator page views with {r['segments']} segments, {r['instances']} instances, "
          f"{r['classes']} classes (median / p95 of {args.runs} rounds, target "
          f"{TARGET_MS:.0f} ms):")  # fmt: skip
    if args.keep:
        print(f"data dir kept: {r['data_dir']}")
    for name, v in r["views"].items():
        flag = "" if v["p95_ms"] <= TARGET_MS else "  over target"
        print(f"  {name:<22s} {v['median_ms']:7.1f} / {v['p95_ms']:7.1f} ms "
              f"{v['bytes'] / 1024:8.1f} KB{flag}")  # fmt: skip


if __name__ == "__main__":
    main()
