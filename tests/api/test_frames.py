"""Frames through the real HTTP API and database: round trip with the worker, idempotency,
concurrency, back-pressure, reads."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from api.client import ApiError, Client
from models.frames import FrameState
from models.images import encode_depth_png
from tests.helpers import frames as f
from tests.helpers.app import process_all
from tests.helpers.live import serve

#: camera optical frame (x right, y down, z forward) looking along map +x, z up
LOOK_ALONG_X = {"x": -0.5, "y": 0.5, "z": -0.5, "w": 0.5}


def run_worker(api, n: int = 1) -> None:
    assert process_all(api) == n


def test_round_trip_wall_at_two_metres(api):
    meta = f.meta(
        frame_id="wall_1",
        pose={"position": {"x": 1.0, "y": 2.0, "z": 0.5}, "orientation": LOOK_ALONG_X},
    )
    color, depth = f.color_png(seed=3), f.depth_png(mm=2000)
    response = api.http.post(
        "/v1/frames", headers=api.headers("robot"), **f.multipart(meta, color, depth)
    )
    assert response.status_code == 202, response.text
    accepted = response.json()
    assert accepted["frame_id"] == "wall_1" and accepted["job_id"].startswith("j_")

    op = api.headers("operator")
    frame = api.http.get("/v1/frames/wall_1", headers=op).json()
    assert frame["state"] == "queued" and frame["summary"] is None
    run_worker(api)

    frame = api.http.get("/v1/frames/wall_1", headers=op).json()
    assert frame["state"] == "processed"
    summary = frame["summary"]
    assert summary["point_count"] == f.WIDTH * f.HEIGHT
    # x = 1 + 2 m; y = 2 - (u - cx) z / fx; z = 0.5 - (v - cy) z / fy
    lo, hi = summary["bbox_min"], summary["bbox_max"]
    assert lo["x"] == pytest.approx(3.0) and hi["x"] == pytest.approx(3.0)
    assert lo["y"] == pytest.approx(2.0 - 31.5 * 2 / 50) and hi["y"] == pytest.approx(2 + 1.26)
    assert lo["z"] == pytest.approx(0.5 - 23.5 * 2 / 50) and hi["z"] == pytest.approx(1.44)
    assert api.http.get("/v1/frames/wall_1/color", headers=op).content == color
    got_depth = api.http.get("/v1/frames/wall_1/depth", headers=op)
    assert got_depth.content == depth and got_depth.headers["content-type"] == "image/png"
    job = api.http.get(f"/v1/jobs/{accepted['job_id']}", headers=op).json()
    assert job["state"] == "done" and job["result"]["point_count"] == 3072


def test_holes_in_depth_are_not_points(api):
    depth = np.full((f.HEIGHT, f.WIDTH), 1500, np.uint16)
    depth[:10] = 0
    response = api.http.post(
        "/v1/frames",
        headers=api.headers("robot"),
        **f.multipart(f.meta(frame_id="holes"), f.color_png(), encode_depth_png(depth)),
    )
    assert response.status_code == 202
    run_worker(api)
    frame = api.ctx.store.frames.get("holes")
    assert frame.summary.point_count == (f.HEIGHT - 10) * f.WIDTH


def test_same_frame_twice_same_answer_and_other_content_conflicts(api):
    parts = f.multipart(f.meta(frame_id="dup"), f.color_png(), f.depth_png())
    first = api.http.post("/v1/frames", headers=api.headers("robot"), **parts)
    second = api.http.post("/v1/frames", headers=api.headers("robot"), **parts)
    assert first.status_code == second.status_code == 202
    assert first.json() == second.json()
    other = f.multipart(f.meta(frame_id="dup"), f.color_png(seed=9), f.depth_png())
    conflict = api.http.post("/v1/frames", headers=api.headers("robot"), **other)
    assert conflict.status_code == 409 and conflict.json()["error"]["field"] == "meta.frame_id"
    assert api.ctx.store.frames.count() == 1 and api.ctx.jobs.count_queued() == 1
    assert api.ctx.store.blobs.count() == 2


def test_concurrent_duplicate_posts_make_one_frame_and_one_job(api):
    color, depth = f.color_png(), f.depth_png()
    answers: list[object] = []
    with serve(api.http.app) as url:
        barrier = threading.Barrier(6)

        def post() -> None:
            with Client(url, api.keys["robot"]) as client:
                barrier.wait()
                answers.append(client.post_frame(f.meta(frame_id="race"), color, depth))

        threads = [threading.Thread(target=post) for _ in range(6)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
    assert len(answers) == 6 and len({a.model_dump_json() for a in answers}) == 1
    assert api.ctx.store.frames.count() == 1
    assert api.ctx.jobs.count_by_state()["queued"] == 1
    assert api.ctx.store.blobs.count() == 2  # the losers' blobs were removed
    assert api.ctx.store.frames.get("race").state == FrameState.QUEUED


def test_frames_without_client_id_get_server_ids(api):
    ids = set()
    for seed in range(3):
        r = api.http.post(
            "/v1/frames",
            headers=api.headers("robot"),
            **f.multipart(f.meta(), f.color_png(seed=seed), f.depth_png()),
        )
        ids.add(r.json()["frame_id"])
    assert len(ids) == 3 and all(i.startswith("f_") for i in ids)


def test_queue_full_answers_429_with_retry_after(api):
    api.ctx.settings.max_queue_length = 2
    codes = []
    for seed in range(3):
        r = api.http.post(
            "/v1/frames",
            headers=api.headers("robot"),
            **f.multipart(f.meta(), f.color_png(seed=seed), f.depth_png()),
        )
        codes.append(r.status_code)
    assert codes == [202, 202, 429]
    assert r.headers["Retry-After"] == str(api.ctx.settings.queue_retry_after_s)
    assert r.json()["error"]["code"] == "queue_full"
    assert api.ctx.store.frames.count() == 2


def test_client_reads_and_lists(api):
    with serve(api.http.app) as url:
        with Client(url, api.keys["robot"]) as robot:
            for i in range(3):
                robot.post_frame(f.meta(frame_id=f"c{i}"), f.color_png(seed=i), f.depth_png())
            assert robot.get_frame("c0").state == FrameState.QUEUED  # its own frame's state
            with pytest.raises(ApiError) as err:
                robot.get_frame_color("c0")  # but not the images: operators read those
            assert err.value.status == 403
        with Client(url, api.keys["operator"]) as op:
            assert [fr.frame_id for fr in op.list_frames(map_id="m1")] == ["c0", "c1", "c2"]
            assert op.get_frame_color("c1") == f.color_png(seed=1)
            with pytest.raises(ApiError) as err:
                op.get_frame("nope")
            assert err.value.status == 404 and err.value.field == "frame_id"
            jobs = op.list_jobs(state="queued")
            assert len(jobs) == 3
            run_worker(api, 3)
            done = op.wait_for_jobs([j.job_id for j in jobs], timeout_s=10)
            assert {j.state.value for j in done} == {"done"}
            page = op.request("GET", "/v1/frames", params={"limit": 2}).json()
            assert page["count"] == 2 and page["next_cursor"] == "c1"


def test_dead_frame_job_marks_frame_failed(api):
    r = api.http.post(
        "/v1/frames",
        headers=api.headers("robot"),
        **f.multipart(f.meta(frame_id="gone"), f.color_png(), f.depth_png()),
    )
    frame = api.ctx.store.frames.get("gone")
    api.ctx.store.blobs.delete(frame.depth_blob)  # the stored depth is lost
    assert process_all(api) == 1  # a lost blob is permanent: dead at the first attempt
    job = api.http.get(f"/v1/jobs/{r.json()['job_id']}", headers=api.headers("operator")).json()
    assert job["state"] == "dead" and "not found" in job["error"]
    failed = api.ctx.store.frames.get("gone")
    assert failed.state == FrameState.FAILED and "not found" in failed.error
    retry = api.http.post(f"/v1/jobs/{job['job_id']}/retry", headers=api.headers("operator"))
    assert retry.status_code == 403
    retry = api.http.post(f"/v1/jobs/{job['job_id']}/retry", headers=api.headers("admin"))
    assert retry.status_code == 200 and retry.json()["state"] == "queued"
    assert api.ctx.store.frames.get("gone").state == FrameState.QUEUED


def test_a_cancelled_frame_is_cancelled_and_can_be_processed_again(api):
    def post():
        return api.http.post("/v1/frames", headers=api.headers("robot"),
                             **f.multipart(f.meta(frame_id="later"), f.color_png(),
                                           f.depth_png()))  # fmt: skip

    def frame_state():
        return api.http.get("/v1/frames/later", headers=api.headers("operator")).json()["state"]

    job_id = post().json()["job_id"]
    op = api.headers("operator")
    assert api.http.post(f"/v1/jobs/{job_id}/cancel", headers=op).json()["state"] == "cancelled"
    assert frame_state() == "cancelled" and api.ctx.jobs.count_queued() == 0
    again = post()  # sent again: wanted after all
    assert again.status_code == 202 and again.json()["job_id"] == job_id
    assert frame_state() == "queued" and api.ctx.jobs.get(job_id).state.value == "queued"
    busy = api.http.post("/v1/frames/later/reprocess", headers=op)
    assert busy.status_code == 409 and busy.json()["error"]["field"] == "frame_id"
    api.http.post(f"/v1/jobs/{job_id}/cancel", headers=op)
    assert api.http.post("/v1/frames/later/reprocess", headers=op).json()["state"] == "queued"
    api.http.post(f"/v1/jobs/{job_id}/cancel", headers=op)
    retry = api.http.post(f"/v1/jobs/{job_id}/retry", headers=api.headers("admin"))
    assert retry.status_code == 200 and frame_state() == "queued"
    assert process_all(api) == 1 and frame_state() == "processed"
    assert api.http.post("/v1/frames/nope/reprocess", headers=op).status_code == 404


def test_frame_whose_enqueue_was_lost_is_repaired(api):
    from service.ingest import repair_unqueued

    r = api.http.post(
        "/v1/frames",
        headers=api.headers("robot"),
        **f.multipart(f.meta(frame_id="lost"), f.color_png(), f.depth_png()),
    )
    job_id = r.json()["job_id"]
    api.ctx.store.db["jobs"].delete_one({"_id": job_id})  # as if the API died before enqueue
    assert repair_unqueued(api.ctx.store, api.ctx.jobs) == 0  # too recent to judge
    frame = api.ctx.store.frames.get("lost")
    api.ctx.store.db["frames"].update_one(
        {"_id": "lost"}, {"$set": {"received_at": frame.received_at.timestamp() - 60}}
    )
    assert repair_unqueued(api.ctx.store, api.ctx.jobs) == 1
    assert api.ctx.jobs.get(job_id).params == {"frame_id": "lost"}
    assert repair_unqueued(api.ctx.store, api.ctx.jobs) == 0
    assert process_all(api) == 1 and api.ctx.store.frames.get("lost").state == FrameState.PROCESSED


def test_a_robot_reads_and_waits_for_its_own_frames(api):
    from models.keys import Role

    bound, _ = api.ctx.store.keys.create(Role.ROBOT, robot_id="r7")
    other, _ = api.ctx.store.keys.create(Role.ROBOT, robot_id="r8")
    r = api.http.post("/v1/frames", headers={"X-API-Key": bound},
                      **f.multipart(f.meta(frame_id="mine", robot_id="r7"), f.color_png(),
                                    f.depth_png()))  # fmt: skip
    assert r.status_code == 202
    assert api.http.get("/v1/frames/mine", headers={"X-API-Key": other}).status_code == 404
    assert api.http.get("/v1/jobs/counts", headers={"X-API-Key": bound}).status_code == 403
    with serve(api.http.app) as url, Client(url, bound) as robot:
        assert robot.get_frame("mine").state == FrameState.QUEUED
        run_worker(api)
        done = robot.wait_for_frames(["mine"], timeout_s=30)
    assert [d.state for d in done] == [FrameState.PROCESSED]


def test_frame_ids_are_scoped_per_robot(api):
    """Two robots may number their frames alike (issue 22): the second robot's frame gets
    a service id of its own, each robot repeats idempotently and reads only its frame."""
    admin = api.headers("admin")
    keys = {}
    for robot in ("r1", "r2"):
        body = {"role": "robot", "name": robot, "robot_id": robot}
        created = api.http.post("/v1/admin/keys", headers=admin, json=body)
        keys[robot] = {"X-API-Key": created.json()["api_key"]}

    def post(robot: str, seed: int):
        parts = f.multipart(f.meta(robot_id=robot, frame_id="000001"), f.color_png(seed=seed),
                            f.depth_png())  # fmt: skip
        return api.http.post("/v1/frames", headers=keys[robot], **parts)

    first, second = post("r1", 1), post("r2", 2)
    assert first.status_code == 202 and second.status_code == 202, second.text
    assert first.json()["frame_id"] == "000001"  # kept as given while free
    assert second.json()["frame_id"] == "000001~r2"
    assert second.json()["client_frame_id"] == "000001"
    assert post("r2", 2).json() == second.json()  # a repeat: the first answer again
    assert post("r2", 3).status_code == 409  # r2's own id with other content
    op = api.headers("operator")
    by_own = api.http.get("/v1/frames/000001", headers=op, params={"robot_id": "r2"}).json()
    assert by_own["frame_id"] == "000001~r2" and by_own["robot_id"] == "r2"
    assert api.http.get("/v1/frames/000001", headers=op).json()["robot_id"] == "r1"
    # a robot key reads its own frame by its own id, never the other robot's
    mine = api.http.get("/v1/frames/000001", headers=keys["r2"]).json()
    assert mine["frame_id"] == "000001~r2"
    assert api.http.get("/v1/frames/000001", headers=keys["r1"]).json()["robot_id"] == "r1"
    assert api.http.get("/v1/frames/000001~r2", headers=keys["r1"]).status_code == 404
    nothing = api.http.get("/v1/frames/000001", headers=op, params={"robot_id": "r9"})
    assert nothing.status_code == 404
    color = api.http.get("/v1/frames/000001/color", headers=op, params={"robot_id": "r2"})
    assert color.content == f.color_png(seed=2)
    for order in ("id", "newest"):  # a scoped id is a cursor like any other
        seen, cursor = [], None
        while True:
            params = {"order": order, "limit": 1, **({"cursor": cursor} if cursor else {})}
            page = api.http.get("/v1/frames", headers=op, params=params)
            assert page.status_code == 200, page.text
            seen += [d["frame_id"] for d in page.json()["data"]]
            if not (cursor := page.json()["next_cursor"]):
                break
        assert sorted(seen) == ["000001", "000001~r2"], order
