"""Retention (issue 23): the ``compact`` job drops the raw images of frames skipped near a
keyframe once their TTL passed, and every answer of every query is the same before and
after; only those images answer 410, and their frames say when they went."""

from __future__ import annotations

import pytest

from service.settings import Settings
from service.store.usage import collection_bytes
from tests.helpers.app import make_harness, process_all
from tests.helpers.scenes import BOX, post_shot, render, table_world

EYE = (3.4, 2.8, 1.45)
BOX_HERE = {1: (0, 2.2, 1.8, 10.0)}
FRAMES = ("k0", "k1", "k2", "k3")  # keyframe, skipped, keyframe (box gone), skipped
NOTHING = {"frames": 0, "processed_frames": 0, "image_bytes_dropped": 0}


@pytest.fixture
def api(wire_db, request):
    """The API keeping skipped frames' images ``request.param`` seconds (default: a ms)."""
    from worker.jobs.process_frame import reset_caches

    reset_caches()
    ttl = getattr(request, "param", 0.001)
    harness = make_harness(
        wire_db, Settings(environment="test", retry_base_delay_s=0.0, skipped_images_ttl_s=ttl)
    )
    with harness.http:
        yield harness


def answers(api) -> dict[str, object]:
    """Every operator query over the scene: JSON bodies, and image bytes by status."""
    h = api.headers("operator")

    def get(path: str, **params):
        r = api.http.get(path, headers=h, params=params)
        return r.status_code, (r.json() if "json" in r.headers["content-type"] else r.content)

    out: dict[str, object] = {}
    for path in ("/v1/instances", "/v1/classes", "/v1/frames", "/v1/maps", "/v1/maps/scene",
                 "/v1/maps/scene/planes"):  # fmt: skip
        out[path] = get(path)
    out["objects"] = get("/v1/maps/scene/objects", at="2026-12-14T09:00:10Z")
    out["changes"] = get(
        "/v1/maps/scene/changes", **{"from": "2026-12-14T09:00:01.5Z", "to": "2026-12-14T09:00:10Z"}
    )
    for fid in FRAMES:
        for tail in ("", "/segments", "/color", "/depth"):
            out[f"/v1/frames/{fid}{tail}"] = get(f"/v1/frames/{fid}{tail}")
    for inst in out["/v1/instances"][1]["data"]:
        iid = inst["instance_id"]
        for tail in ("", "/last-seen", "/history"):
            out[f"/v1/instances/{iid}{tail}"] = get(f"/v1/instances/{iid}{tail}")
    for cls in out["/v1/classes"][1]["data"]:
        out[f"/v1/classes/{cls['class_id']}/history"] = get(
            f"/v1/classes/{cls['class_id']}/history"
        )
    for fid in ("k0", "k2"):
        for seg in out[f"/v1/frames/{fid}/segments"][1]["data"]:
            out[f"/v1/segments/{seg['segment_id']}/crop.png"] = get(
                f"/v1/segments/{seg['segment_id']}/crop.png"
            )
    return out


def post_scene(api) -> None:
    world = table_world({"box": BOX})
    for n, (fid, objects, seed) in enumerate(
        [("k0", BOX_HERE, 0), ("k1", BOX_HERE, 1), ("k2", {}, 2), ("k3", {}, 3)]
    ):
        post_shot(api, render(world, objects, eye=EYE, seed=seed), fid, n)


def test_compaction_drops_skipped_images_and_no_answer_changes(api):
    post_scene(api)
    assert process_all(api) == 2  # the two keyframes
    before = answers(api)
    blobs_before = collection_bytes(api.ctx.store.db)["blobs"]["bytes"]

    api.ctx.jobs.enqueue("compact", {}, job_id="compact-test")
    assert process_all(api) == 1
    result = api.ctx.jobs.get("compact-test").result
    sizes = sum(
        before[f"/v1/frames/{f}"][1][k]["bytes"] for f in ("k1", "k3") for k in ("color", "depth")
    )
    assert result == {"frames": 2, "processed_frames": 0, "image_bytes_dropped": sizes}
    after = answers(api)

    for fid in ("k1", "k3"):
        for image in ("color", "depth"):
            path = f"/v1/frames/{fid}/{image}"
            assert before[path][0] == 200 and after[path][0] == 410
            assert after[path][1]["error"]["code"] == "gone"
            before.pop(path), after.pop(path)
        frame = after[f"/v1/frames/{fid}"][1]
        assert frame["images_dropped_at"] is not None and frame["state"] == "skipped"
        frame["images_dropped_at"] = None  # the one field that changed
    listed = after["/v1/frames"][1]["data"]
    for f in listed:
        f["images_dropped_at"] = None
    assert after == before
    assert collection_bytes(api.ctx.store.db)["blobs"]["bytes"] < blobs_before - sizes * 0.9

    api.ctx.jobs.enqueue("compact", {}, job_id="compact-again")  # nothing left: a no-op
    assert process_all(api) == 1
    assert api.ctx.jobs.get("compact-again").result == NOTHING


@pytest.mark.parametrize("api", [0.0], indirect=True)
def test_with_no_ttl_skipped_images_are_never_written(api):
    post_scene(api)
    assert process_all(api) == 2
    stored = {d["_id"] for d in api.ctx.store.db["blobs"].find({}, {"_id": 1})}
    for fid in ("k0", "k2"):
        doc = api.ctx.store.frames.get(fid)
        assert {doc.color_blob, doc.depth_blob} <= stored
    for fid in ("k1", "k3"):  # stored without images: nothing to drop later
        doc = api.ctx.store.frames.get(fid)
        assert (doc.color_blob, doc.depth_blob, doc.images_until) == ("", "", None)
    for fid in ("k1", "k3"):
        frame = api.http.get(f"/v1/frames/{fid}", headers=api.headers("operator")).json()
        assert frame["state"] == "skipped" and frame["images_dropped_at"] is not None
        r = api.http.get(f"/v1/frames/{fid}/color", headers=api.headers("operator"))
        assert r.status_code == 410
    api.ctx.jobs.enqueue("compact", {}, job_id="compact-none")
    assert process_all(api) == 1
    assert api.ctx.jobs.get("compact-none").result == NOTHING


def _without_dropped_images(out: dict[str, object], frames: tuple[str, ...]) -> None:
    """``out`` with the dropped images' answers taken out and ``images_dropped_at`` cleared
    (asserting they are 410 and set)."""
    for fid in frames:
        for image in ("color", "depth"):
            status, body = out.pop(f"/v1/frames/{fid}/{image}")
            assert status == 410 and body["error"]["code"] == "gone"  # type: ignore[index]
        frame = out[f"/v1/frames/{fid}"][1]  # type: ignore[index]
        assert frame["images_dropped_at"] is not None
        frame["images_dropped_at"] = None
    for f in out["/v1/frames"][1]["data"]:  # type: ignore[index]
        f["images_dropped_at"] = None


def test_processed_frames_images_go_after_their_days_and_no_answer_changes(api):
    """``OBJECTWORLD_PROCESSED_IMAGES_KEEP_DAYS``: the scheduler's compact jobs carry it;
    processed frames older than that lose their raw images, and every query answers as
    before (segments keep their crops, points and descriptors)."""
    from service.scheduler import Scheduler

    post_scene(api)
    assert process_all(api) == 2
    api.ctx.jobs.enqueue("compact", {}, job_id="compact-skipped")  # the skipped ones first
    assert process_all(api) == 1
    before = answers(api)
    scheduler = Scheduler(api.ctx.store, api.ctx.jobs, compact_interval_s=60,
                          processed_images_keep_days=1e-9)  # fmt: skip
    (job_id,) = scheduler.tick()
    assert api.ctx.jobs.get(job_id).params == {"processed_images_keep_days": 1e-9}
    assert process_all(api) == 1
    result = api.ctx.jobs.get(job_id).result
    sizes = sum(
        before[f"/v1/frames/{f}"][1][k]["bytes"] for f in ("k0", "k2") for k in ("color", "depth")
    )
    assert result == {"frames": 2, "processed_frames": 2, "image_bytes_dropped": sizes}
    after = answers(api)
    _without_dropped_images(before, ("k1", "k3"))
    _without_dropped_images(after, FRAMES)
    for fid in ("k0", "k2"):
        before.pop(f"/v1/frames/{fid}/color"), before.pop(f"/v1/frames/{fid}/depth")
    assert after == before
    from service.errors import NotFound

    for fid in FRAMES:  # the images themselves are gone from the database
        doc = api.ctx.store.frames.get(fid)
        for blob in (doc.color_blob, doc.depth_blob):
            with pytest.raises(NotFound):
                api.ctx.store.blobs.get(blob)
