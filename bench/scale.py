"""``make bench-scale``: does association cost grow with the map, and is last-seen fast?

1. Start ``objectworld up`` (one worker), patrol session 0 of the ``tiny`` world: its
   segments are the templates.
2. POST session 1 once, not timed: every later frame then has at least as many earlier
   frames around it as association aligns with (``MAX_ICP_FRAMES``), so both timed rounds
   below do the same ICP work and differ only in the size of the map (without it, the
   round at 50,000 aligned with the frames of the round at 1,000 too, which the first
   round could not).
3. Fill the map with copies of the templates (with their descriptors, grid cells and
   dimension-index entries) at other places until it holds N segments, then POST session 1
   of ``tiny`` again under new frame ids and read the association time of each frame from
   its summary. N = 1,000 and 50,000.
4. Fill on (light documents) to 100,000 segments with one instance and class per object,
   and time ``GET /v1/classes/{id}/last-seen`` over HTTP (p50/p95).
"""

from __future__ import annotations

import argparse
import json
import random
import statistics
import time
from typing import Any

import pymongo
from pymongo import UpdateOne

from api.client import Client
from bench.runner import running_service
from models.images import encode_color_png, encode_depth_png
from service.embedded import discover
from service.store.cells import SEGMENTS_PER_CELL
from service.store.segments import pack_hull, unpack_hull
from service.store.shapes import SEGMENTS_PER_BUCKET, ShapeEntry, bucket, encode_entry
from sim.patrol import render_patrol
from sim.robot import frame_meta
from sim.scenario import build_scenario
from sim.world import load_world
from worker.descriptors import CELL_OFFSET

MAP = "tiny"
OBJECT_SPACING_M = 2.0  # fillers stand on a grid far from the real table
CELL_M = 0.2


def _post_session(robot: Client, session: int, prefix: str) -> list[str]:
    world = load_world(MAP)
    jobs = []
    for frame in render_patrol(world, scenario=build_scenario(world), sessions=[session]):
        meta = frame_meta(frame, MAP)
        meta["frame_id"] = f"{prefix}-{frame.view.frame_id}"
        accepted = robot.post_frame(meta, encode_color_png(frame.rendered.color),
                                    encode_depth_png(frame.rendered.depth_mm))  # fmt: skip
        if accepted.job_id:
            jobs.append(accepted.job_id)
    return jobs


def _shift_cells(cells: list[int], dx: int, dy: int) -> list[int]:
    out = []
    for c in cells:
        ix, iy = divmod(c, 2 * CELL_OFFSET)
        out.append((ix + dx) * 2 * CELL_OFFSET + iy + dy)
    return out


class Filler:
    """Copies template segments to far-away places, as the pipeline would have written them."""

    def __init__(self, db: Any) -> None:
        self.db = db
        self.templates = list(db["segments"].find({"map_id": MAP}))
        self.descriptors = {d["_id"]: d for d in db["segment_descriptors"].find()}
        self.count = len(self.templates)
        self.next_object = 0
        self.next_id = 10**6

    def fill(self, target: int, *, with_descriptors: bool, batch: int = 500) -> None:
        while self.count < target:
            segs, descs, instances, classes = [], [], [], []
            cells: dict[str, list[Any]] = {}
            shapes: dict[str, list[Any]] = {}
            for _ in range(min(batch, target - self.count)):
                t = random.choice(self.templates)
                obj = self.next_object // 20  # 20 sightings per filler object
                gx, gy = obj % 500, obj // 500
                dx = int((gx + 10) * OBJECT_SPACING_M / CELL_M)
                dy = int((gy + 10) * OBJECT_SPACING_M / CELL_M)
                sid = f"fill-{self.count}:0"
                iid = cid = self.next_id + obj
                doc = {**t, "_id": sid, "frame_id": f"fill-{self.count}", "instance_id": iid,
                       "class_id": cid, "stamp": t["stamp"] - 86400.0 + self.next_object,
                       "cells": _shift_cells(t.get("cells") or [], dx, dy)}  # fmt: skip
                shift = {"x": dx * CELL_M, "y": dy * CELL_M, "z": 0.0}
                doc["centroid"] = {k: t["centroid"][k] + shift[k] for k in "xyz"}
                doc["hull"] = pack_hull(unpack_hull(t["hull"]) + [shift["x"], shift["y"]])
                segs.append(doc)
                if with_descriptors and t["_id"] in self.descriptors:
                    descs.append({**self.descriptors[t["_id"]], "_id": sid})
                for c in doc["cells"]:
                    cells.setdefault(f"{MAP}|{c}", []).append(sid)
                dims = (t["dims"]["height"], t["dims"]["width"], t["dims"]["depth"])
                key = "|".join(str(v) for v in bucket(dims))
                entry = ShapeEntry(sid, dims, t["view_depth_m"], doc["stamp"])
                shapes.setdefault(f"{MAP}|{key}", []).append(encode_entry(entry))
                if self.next_object % 20 == 0:
                    sighting = {"stamp": doc["stamp"], "map_id": MAP, "position": doc["centroid"],
                                "plane_id": doc["plane_id"], "frame_id": doc["frame_id"],
                                "segment_id": sid, "instance_id": iid}  # fmt: skip
                    base = {"seq": iid, "alias_of": 0, "sightings": 20, "first_seen": sighting,
                            "last_seen": sighting, "created_at": time.time()}  # fmt: skip
                    instances.append({"_id": iid, "map_id": MAP, "class_id": cid, **base})
                    classes.append({"_id": cid, **base})
                self.next_object += 1
                self.count += 1
            self.db["segments"].insert_many(segs, ordered=False)
            if descs:
                self.db["segment_descriptors"].insert_many(descs, ordered=False)
            if instances:
                self.db["instances"].insert_many(instances, ordered=False)
                self.db["classes"].insert_many(classes, ordered=False)
            _push_ids(self.db["cells"], cells, SEGMENTS_PER_CELL)
            _push_ids(self.db["shape_index"], shapes, SEGMENTS_PER_BUCKET)


def _push_ids(coll: Any, ids: dict[str, list[Any]], keep: int) -> None:
    """Append entries (segment ids, or shape entries) to index documents, keeping the newest
    ``keep`` as the store does."""
    push = {k: {"$push": {"segs": {"$each": v, "$slice": -keep}}} for k, v in ids.items()}
    coll.bulk_write([UpdateOne({"_id": k}, u, upsert=True) for k, u in push.items()], ordered=False)


def _association_ms(admin: Client, jobs: list[str]) -> list[float]:
    done = admin.wait_for_jobs(jobs, timeout_s=1800)
    return [float(j.result["timings_ms"]["association"]) for j in done if j.result]


def run(
    sizes: tuple[int, int] = (1000, 50000), lookups: int = 100_000, queries: int = 300
) -> dict[str, Any]:
    with running_service(workers=1) as service:
        with Client(service.url, service.admin_key) as admin:
            robot = Client(service.url, admin.create_key("robot").api_key)
            admin.wait_for_jobs(_post_session(robot, 0, "t0"), timeout_s=600)
            client: pymongo.MongoClient[dict[str, Any]] = pymongo.MongoClient(
                discover(service.data_dir)
            )
            filler = Filler(client["objectworld"])
            result: dict[str, Any] = {"templates": filler.count}
            admin.wait_for_jobs(_post_session(robot, 1, "warm"), timeout_s=600)
            filler.count = client["objectworld"]["segments"].count_documents({"map_id": MAP})
            for n in sizes:
                t0 = time.monotonic()
                filler.fill(n, with_descriptors=True)
                fill_s = time.monotonic() - t0
                ms = _association_ms(admin, _post_session(robot, 1, f"at{n}"))
                result[f"association_ms_at_{n}"] = {"median": statistics.median(ms), "frames": ms,
                                                    "fill_s": round(fill_s, 1)}  # fmt: skip
            filler.fill(lookups, with_descriptors=False)
            class_ids = [d["_id"] for d in client["objectworld"]["classes"].find({}, {"_id": 1})]
            times = []
            for cid in random.sample(class_ids, min(queries, len(class_ids))):
                start = time.perf_counter()
                admin.class_last_seen(int(cid))
                times.append(1000 * (time.perf_counter() - start))
            times.sort()
            result["segments_for_last_seen"] = client["objectworld"][
                "segments"
            ].estimated_document_count()
            p50, p95 = times[len(times) // 2], times[int(0.95 * len(times))]
            result["last_seen_ms"] = {"p50": p50, "p95": p95, "queries": len(times)}
            a, b = (result[f"association_ms_at_{n}"]["median"] for n in sizes)
            result["association_ratio"] = b / a if a else 0.0
            robot.close()
            client.close()
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--small", type=int, default=1000)
    parser.add_argument("--large", type=int, default=50000)
    parser.add_argument("--lookups", type=int, default=100000)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    r = run((args.small, args.large), args.lookups)
    if args.json:
        print(json.dumps(r, indent=1))
        return
    small, large = r[f"association_ms_at_{args.small}"], r[f"association_ms_at_{args.large}"]
    print(f"association per frame (median of {len(small['frames'])} frames of tiny session 1):")
    print(f"  {args.small:>7d} segments in the map: {small['median']:.0f} ms")
    print(f"  {args.large:>7d} segments in the map: {large['median']:.0f} ms "
          f"(ratio {r['association_ratio']:.2f})")  # fmt: skip
    ls = r["last_seen_ms"]
    print(f"last-seen over HTTP with {r['segments_for_last_seen']} segments: "
          f"p50 {ls['p50']:.1f} ms, p95 {ls['p95']:.1f} ms ({ls['queries']} queries)")  # fmt: skip


if __name__ == "__main__":
    main()
