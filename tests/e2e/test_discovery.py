"""Discovery through the real HTTP API and database: constructed scenes are posted as
frames, processed by the worker, and read back with every operator query."""

from __future__ import annotations

import dataclasses
import tempfile

import cv2
import numpy as np
import open3d as o3d
import pytest

from tests.helpers.app import process_all
from tests.helpers.scenes import (
    BLUE_MUG,
    BOX,
    RED_MUG,
    TABLE_HEIGHT,
    post_shot,
    render,
    table_world,
)

EYES = [(3.4, 2.8, 1.45), (3.25, 2.95, 1.5), (1.7, 2.9, 1.45)]


def post_views(api, world, objects, name, *, seed=0, seconds=0):
    """The scene seen from the first two EYES, posted as frames ``{name}_0``, ``{name}_1``."""
    for i, eye in enumerate(EYES[:2]):
        shot = render(world, objects, eye=eye, seed=seed + i)
        post_shot(api, shot, f"{name}_{i}", seconds=seconds + i)


def get(api, path, **params):
    r = api.http.get(path, headers=api.headers("operator"), params=params)
    assert r.status_code == 200, r.text
    return r.json()


@pytest.fixture
def boxes(api):
    """Two identical boxes on the table, seen from three viewpoints."""
    world = table_world({"box": BOX})
    objects = {1: (0, 2.2, 1.8, 10.0), 2: (0, 2.85, 2.25, 80.0)}
    for i, eye in enumerate(EYES):
        post_shot(api, render(world, objects, eye=eye, seed=i), f"box_{i}", seconds=10 * i)
    assert process_all(api) == len(EYES)
    return api


def test_two_identical_boxes_are_two_instances_and_one_class(boxes):
    api = boxes
    instances = get(api, "/v1/instances", map_id="scene")["data"]
    classes = get(api, "/v1/classes")["data"]
    assert len(instances) == 2, instances
    assert len(classes) == 1 and classes[0]["instance_count"] == 2
    assert sorted(classes[0]["instance_ids"]) == sorted(i["instance_id"] for i in instances)
    for inst in instances:
        assert inst["sightings"] == len(EYES)  # each box in every frame, one segment each
        assert inst["class_id"] == classes[0]["class_id"]


def test_sightings_put_the_object_where_its_fused_views_are(boxes):
    """The third eye looks at box 1 from the other end of the table: that view's centroid is
    5 cm from the first two, but its sighting is the union of all three views. The first
    view saw one side only (its centroid 4 cm off the box's centre, x = 2.2); once the
    third view's union overlapped it, its sighting takes that union's centre, moved into
    its own frame (within 1.5 cm of the centre; the frames' ICP corrections, not the
    poses, which are exact here, keep the rest apart)."""
    api = boxes
    near = [i for i in get(api, "/v1/instances", map_id="scene")["data"]
            if abs(i["last_seen"]["position"]["x"] - 2.2) < 0.2]  # fmt: skip
    assert len(near) == 1
    history = get(api, f"/v1/instances/{near[0]['instance_id']}/history")["data"]
    assert [s["frame_id"] for s in history] == ["box_0", "box_1", "box_2"]
    xy = lambda p: np.array([p["x"], p["y"]])  # noqa: E731
    positions = [xy(s["position"]) for s in history]
    centroids = [xy(get(api, f"/v1/segments/{s['segment_id']}")["centroid"]) for s in history]
    assert np.linalg.norm(centroids[2] - centroids[0]) > 0.04
    assert abs(centroids[0][0] - 2.2) > 0.035  # the first view: one side of the box
    assert abs(positions[0][0] - 2.2) < 0.015  # ... its sighting: the union of all three
    assert abs(positions[2][0] - 2.2) < 0.03  # the union, in the third view's frame
    last = get(api, f"/v1/instances/{near[0]['instance_id']}/last-seen")
    assert xy(last["position"]) == pytest.approx(positions[2])


@pytest.mark.parametrize("max_gain", [1.5, 1.0])
def test_a_view_taken_at_another_exposure_is_the_same_instance(api, monkeypatch, max_gain):
    """The box seen again 40% darker (the camera's auto exposure): its histograms no longer
    match (distance 0.52, 4 bins a channel) but do once its brightness is matched as far as
    ``worker.association.MAX_EXPOSURE_GAIN`` allows; with no gain allowed it is a new
    instance."""
    monkeypatch.setattr("worker.association.MAX_EXPOSURE_GAIN", max_gain)
    world = table_world({"box": BOX})
    objects = {1: (0, 2.5, 2.0, 30.0)}
    post_shot(api, render(world, objects, eye=EYES[0], seed=0), "bright", seconds=0)
    dark = render(world, objects, eye=EYES[1], seed=1)
    color = (dark.rendered.color.astype(np.float32) * 0.6).astype(np.uint8)
    dark = dataclasses.replace(dark, rendered=dataclasses.replace(dark.rendered, color=color))
    post_shot(api, dark, "dark", seconds=1)
    assert process_all(api) == 2
    instances = get(api, "/v1/instances", map_id="scene")["data"]
    assert len(instances) == (1 if max_gain > 1 else 2), instances


def test_a_sighting_takes_in_views_older_than_its_candidates(api, monkeypatch):
    """Two views of the box from behind, then four from the front: the last sighting's
    candidates are the three newest views, all from the front, but its position also
    takes in the views from behind (``FUSION_VIEWS_PER_INSTANCE``) and lies on the box's
    centre line (y = 2.0); without them it is 2 cm to the front."""
    world = table_world({"box": BOX})
    eyes = [(1.9, 1.0, 1.45), (3.1, 1.0, 1.45), (3.4, 2.8, 1.45), (3.25, 2.95, 1.5),
            (2.5, 3.0, 1.5), (1.7, 2.9, 1.45)]  # fmt: skip
    last_y = {}
    for map_id, views in (("with", 12), ("without", 0)):
        monkeypatch.setattr("worker.jobs.associate.FUSION_VIEWS_PER_INSTANCE", views)
        for i, eye in enumerate(eyes):
            shot = render(world, {1: (0, 2.5, 2.0, 0.0)}, eye=eye, seed=i)
            post_shot(api, shot, f"{map_id}_{i}", seconds=i, map_id=map_id)
        assert process_all(api) == len(eyes)
        [instance] = get(api, "/v1/instances", map_id=map_id)["data"]
        assert instance["sightings"] == len(eyes)
        last_y[map_id] = instance["last_seen"]["position"]["y"]
    assert last_y["with"] == pytest.approx(2.0, abs=0.006)
    assert last_y["without"] > 2.015


def inside_only(shot, *, depth_in_m=0.05, heights=(0.03, 0.09)):
    """The shot with the box's surface unmeasured but for a brown patch seen 5 cm inside
    it, between ``heights`` above the table and in the middle of its image columns: the
    kitchen's mug whose white wall gave no depth, only the tea inside."""
    r = shot.rendered
    cam = shot.camera
    depth = r.true_depth_m.astype(np.float64)
    v, u = np.nonzero(r.object_ids == 1)
    z = depth[v, u]
    rays = np.column_stack([(u - cam.cx) / cam.fx, (v - cam.cy) / cam.fy, np.ones_like(z)])
    height = (rays * z[:, None]) @ shot.pose[:3, :3].T[:, 2] + shot.pose[2, 3] - TABLE_HEIGHT
    lo, hi = np.percentile(u, [30, 70])
    keep = (height >= heights[0]) & (height <= heights[1]) & (u >= lo) & (u <= hi)
    depth_mm = r.depth_mm.copy()
    depth_mm[v, u] = 0
    depth_mm[v[keep], u[keep]] = np.round((z[keep] + depth_in_m) * 1000).astype(np.uint16)
    color = r.color.copy()
    color[v[keep], u[keep]] = (110, 70, 35)
    rendered = dataclasses.replace(r, color=color, depth_mm=depth_mm)
    return dataclasses.replace(shot, rendered=rendered)


@pytest.mark.parametrize("inside_fraction", [0.9, 1.1])
def test_a_patch_seen_inside_an_object_is_part_of_it(api, monkeypatch, inside_fraction):
    """The box seen whole; then only a brown patch 5 cm inside it has depth: far too small
    to share a tenth of a whole view's voxels (Mason's overlap test), but it lies inside the
    footprint of the box's views and below their top, so it is a part of the box
    (``worker.association.part_of``). The next whole view still finds the box's own views
    as candidates (a part is not one, not even with a single candidate per instance). With
    the test off the patch is an instance of its own."""
    monkeypatch.setattr("worker.association.INSIDE_FRACTION", inside_fraction)
    monkeypatch.setattr("worker.jobs.associate.CANDIDATES_PER_INSTANCE", 1)
    world = table_world({"box": BOX})
    objects = {1: (0, 2.5, 2.0, 30.0)}
    for i, eye in enumerate(EYES[:2]):
        post_shot(api, render(world, objects, eye=eye, seed=i), f"whole_{i}", seconds=i)
    patch = inside_only(render(world, objects, eye=EYES[2], seed=2))
    post_shot(api, patch, "patch", seconds=2)
    post_shot(api, render(world, objects, eye=EYES[0], seed=3), "whole_3", seconds=3)
    assert process_all(api) == 4
    [segment] = get(api, "/v1/frames/patch/segments")["data"]
    assert segment["dims"]["height"] < 0.12, segment["dims"]
    instances = get(api, "/v1/instances", map_id="scene")["data"]
    if inside_fraction <= 1:
        assert len(instances) == 1 and instances[0]["sightings"] == 4, instances
        edges = [
            e
            for e in api.ctx.store.edges.for_map("scene", "instance")
            if e.a == segment["segment_id"] and e.passed
        ]
        [scores] = [e.scores for e in edges]
        assert scores["inside"] >= 0.9 and scores["b_in_a"] < 0.1 * scores["b_voxels"], scores
    else:
        assert sorted(i["sightings"] for i in instances) == [1, 3], instances


def test_a_lower_object_put_where_another_stood_is_a_new_instance(api):
    """Same place, same colours, 30 cm vs 12 cm tall: the voxels overlap and the histograms
    match, but the height above the table does not (``similar_height``)."""
    low = {**BOX, "size": [0.2, 0.1, 0.12]}
    world = table_world({"tall": BOX, "low": low})
    post_views(api, world, {1: (0, 2.5, 2.0, 30.0)}, "t")
    post_views(api, world, {2: (1, 2.5, 2.0, 30.0)}, "l", seed=9, seconds=60)
    assert process_all(api) == 4
    instances = get(api, "/v1/instances", map_id="scene")["data"]
    assert len(instances) == 2, instances
    assert sorted(i["sightings"] for i in instances) == [2, 2]


def test_a_copy_12_percent_smaller_put_where_the_box_stood_is_another_object(api):
    """Generated world 100's confuser: a grey box 17.5 x 12.3 x 7.4 cm seen six times,
    then its copy 12 % smaller (6.5 cm tall) in its place, same grey. Voxels overlap,
    histograms match, and the heights (9 mm apart, a ratio of 0.88) passed the instance
    test of a 0.8 ratio or 2 cm. Measured by their top layers
    (``worker.descriptors.top_of``), the box's six views agree within a millimetre, which
    sets the noise its height is judged with (``decisions.consensus_height``): the copy
    is another instance, and of another class."""
    grey = {"shape": "box", "size": [0.175, 0.123, 0.074],
            "appearance": {"kind": "solid", "colors": [[140, 140, 145]]}}  # fmt: skip
    copy = {**grey, "size": [0.154, 0.108, 0.065]}
    world = table_world({"grey": grey, "copy": copy})
    for k in range(3):
        post_views(api, world, {1: (0, 2.5, 2.0, 30.0)}, f"g{k}", seed=2 * k, seconds=2 * k)
    post_views(api, world, {2: (1, 2.5, 2.0, 30.0)}, "c", seed=9, seconds=60)
    assert process_all(api) == 8
    frames = [f"g{k}_{i}" for k in range(3) for i in range(2)] + ["c_0", "c_1"]
    heights = {f: get(api, f"/v1/frames/{f}/segments")["data"][0]["dims"]["height"]
               for f in frames}  # fmt: skip
    for f, h in heights.items():
        assert h == pytest.approx(0.074 if f[0] == "g" else 0.065, abs=0.002), heights
    instances = get(api, "/v1/instances", map_id="scene")["data"]
    assert sorted(i["sightings"] for i in instances) == [2, 6], instances
    assert len({i["class_id"] for i in instances}) == 2, instances


def test_a_view_with_the_top_cut_off_is_still_the_same_instance(api):
    """The box seen whole, then from low and close with its top above the image: that view
    measures it 23.5 of its 30 cm (below the 0.8 height ratio, tops 6.5 cm apart), but the
    top is cut off (``top_hidden``), so its height is only a lower bound: one instance."""
    world = table_world({"box": BOX})
    objects = {1: (0, 2.5, 2.0, 30.0)}
    post_shot(api, render(world, objects, eye=EYES[0], seed=0), "whole", seconds=0)
    low = render(world, objects, eye=(3.1, 2.5, 0.95), target=(2.5, 2.0, 0.64), seed=1)
    post_shot(api, low, "cut", seconds=1)
    assert process_all(api) == 2
    heights = sorted(
        get(api, f"/v1/frames/{f}/segments")["data"][0]["dims"]["height"] for f in ("cut", "whole")
    )
    assert heights[0] < 0.8 * heights[1] and heights[1] == pytest.approx(0.30, abs=0.01)
    instances = get(api, "/v1/instances")["data"]
    assert len(instances) == 1 and instances[0]["sightings"] == 2, instances


def test_a_box_and_its_slightly_smaller_copy_are_two_classes(api):
    """Same colour, same orientation, 30 cm vs 27.5 cm tall (every dimension ratio above
    V = 0.84, so histogram, ratio and VFH all pass): the heights above the table differ by
    more than ``CLASS_HEIGHT_TOLERANCE_M``."""
    big = {**BOX, "appearance": {"kind": "solid", "colors": [[230, 190, 40]]}}
    small = {**big, "size": [0.19, 0.095, 0.275]}
    world = table_world({"big": big, "small": small})
    objects = {1: (0, 2.2, 1.8, 10.0), 2: (1, 2.6, 2.3, 10.0)}
    post_views(api, world, objects, "pair")
    assert process_all(api) == 2
    instances = get(api, "/v1/instances")["data"]
    classes = get(api, "/v1/classes")["data"]
    assert len(instances) == 2 and len(classes) == 2, (instances, classes)


YELLOW = {"kind": "solid", "colors": [[230, 200, 30]]}


@pytest.mark.parametrize("split", [0.425, None])
def test_a_yellow_cube_and_a_yellow_cylinder_are_two_classes(api, split):
    """The office world's confusers: same colour, same 12 cm size, so histogram, dimension
    ratio and VFH all pass; only the side-normal test (``side_flatness_split``) tells the
    flat sides from the round. With it switched off they are one class."""
    cube = {"shape": "box", "size": [0.12, 0.12, 0.12], "appearance": YELLOW}
    cylinder = {"shape": "cylinder", "size": [0.12, 0.12, 0.12], "appearance": YELLOW}
    r = api.http.put(
        "/v1/maps/scene/settings",
        headers=api.headers("admin"),
        json={"side_flatness_split": split},
    )
    assert r.status_code == 200 and r.json()["settings"]["side_flatness_split"] == split
    world = table_world({"cube": cube, "cylinder": cylinder})
    objects = {1: (0, 2.3, 1.9, 25.0), 2: (1, 2.75, 2.15, 25.0)}
    post_views(api, world, objects, "yellow")
    assert process_all(api) == 2
    instances = get(api, "/v1/instances")["data"]
    classes = get(api, "/v1/classes")["data"]
    assert len(instances) == 2, instances
    assert len(classes) == (2 if split else 1), classes
    segments = get(api, "/v1/frames/yellow_0/segments")["data"]
    assert sorted(s["flatness"] >= 0.425 for s in segments) == [False, True]


def test_red_and_blue_mug_are_two_classes(api):
    world = table_world({"red": RED_MUG, "blue": BLUE_MUG})
    objects = {1: (0, 2.3, 1.9, 0.0), 2: (1, 2.75, 2.15, 0.0)}
    post_views(api, world, objects, "mug")
    process_all(api)
    classes = get(api, "/v1/classes")["data"]
    instances = get(api, "/v1/instances")["data"]
    assert len(instances) == 2 and len(classes) == 2
    assert {c["instance_count"] for c in classes} == {1}


def test_the_same_frame_twice_adds_nothing_new(boxes):
    api = boxes
    world = table_world({"box": BOX})
    objects = {1: (0, 2.2, 1.8, 10.0), 2: (0, 2.85, 2.25, 80.0)}
    before_i = get(api, "/v1/instances")["data"]
    before_c = get(api, "/v1/classes")["data"]
    shot = render(world, objects, eye=EYES[0], seed=0)  # identical content, new frame id
    post_shot(api, shot, "box_again", seconds=100)
    assert process_all(api) == 1
    after_i = get(api, "/v1/instances")["data"]
    assert [i["instance_id"] for i in after_i] == [i["instance_id"] for i in before_i]
    assert [c["class_id"] for c in get(api, "/v1/classes")["data"]] == [
        c["class_id"] for c in before_c
    ]
    assert all(a["sightings"] == b["sightings"] + 1 for a, b in zip(after_i, before_i, strict=True))


def test_rerunning_frames_hits_the_icp_cache(boxes):
    api = boxes
    store = api.ctx.store
    first = [store.frames.get(f"box_{i}").summary for i in range(len(EYES))]
    assert sum(s.icp_runs for s in first) >= 1
    assert all(s.cpu_ms is not None and s.cpu_ms > 0 for s in first)  # the job's own CPU
    cached = store.icp_cache.count()
    # a second pass over the same frames (their segments lost, as after a crash)
    for i in range(len(EYES)):
        store.db["segments"].delete_many({"frame_id": f"box_{i}"})
        store.db["frames"].update_one({"_id": f"box_{i}"}, {"$set": {"state": "queued"}})
        api.ctx.jobs.enqueue("process_frame", {"frame_id": f"box_{i}"}, job_id=f"again_{i}")
    assert process_all(api) == len(EYES)
    second = [store.frames.get(f"box_{i}").summary for i in range(len(EYES))]
    assert sum(s.icp_runs for s in second) == 0
    assert sum(s.icp_cache_hits for s in second) >= sum(s.icp_runs for s in first)
    assert store.icp_cache.count() == cached


def test_queries_on_instances_segments_and_maps(boxes):
    api = boxes
    inst = get(api, "/v1/instances")["data"][0]
    iid, cid = inst["instance_id"], inst["class_id"]
    assert get(api, f"/v1/instances/{iid}")["instance_id"] == iid
    seen = get(api, f"/v1/instances/{iid}/last-seen")
    assert seen["frame_id"] == f"box_{len(EYES) - 1}" and seen["class_id"] == cid
    assert seen["position"]["z"] == pytest.approx(0.9, abs=0.15) and seen["plane_id"]
    history = get(api, f"/v1/instances/{iid}/history")["data"]
    assert [h["frame_id"] for h in history] == [f"box_{i}" for i in range(len(EYES))]
    stamps = [h["stamp"] for h in history]
    assert stamps == sorted(stamps)
    window = get(api, f"/v1/instances/{iid}/history", **{"from": history[1]["stamp"]})["data"]
    assert len(window) == len(EYES) - 1
    page = get(api, f"/v1/instances/{iid}/history", limit=1)
    assert page["count"] == 1 and page["next_cursor"]
    rest = get(api, f"/v1/instances/{iid}/history", limit=5, cursor=page["next_cursor"])
    assert [h["frame_id"] for h in page["data"] + rest["data"]] == [h["frame_id"] for h in history]
    found_class = get(api, f"/v1/classes/{cid}")
    assert iid in found_class["instance_ids"] and found_class["exemplar_segment_ids"]
    assert get(api, f"/v1/classes/{cid}/last-seen")["class_id"] == cid
    assert len(get(api, f"/v1/classes/{cid}/history")["data"]) == 2 * len(EYES)

    seg_id = history[0]["segment_id"]
    seg = get(api, f"/v1/segments/{seg_id}")
    assert seg["instance_id"] == iid and seg["dims"]["height"] == pytest.approx(0.3, abs=0.02)
    crop = api.http.get(f"/v1/segments/{seg_id}/crop.png", headers=api.headers("operator"))
    rgba = cv2.imdecode(np.frombuffer(crop.content, np.uint8), cv2.IMREAD_UNCHANGED)
    assert rgba.ndim == 3 and rgba.shape[2] == 4 and (rgba[..., 3] > 0).any()
    ply = api.http.get(f"/v1/segments/{seg_id}/points.ply", headers=api.headers("operator"))
    with tempfile.NamedTemporaryFile(suffix=".ply") as fh:
        fh.write(ply.content)
        fh.flush()
        cloud = o3d.io.read_point_cloud(fh.name)
    pts = np.asarray(cloud.points)
    assert len(pts) > 50 and cloud.has_colors()
    assert np.allclose(
        pts.mean(axis=0)[:2], [seg["centroid"]["x"], seg["centroid"]["y"]], atol=0.03
    )

    segments = get(api, f"/v1/frames/{history[0]['frame_id']}/segments")["data"]
    assert seg_id in [s["segment_id"] for s in segments]
    assert all(s["mask"]["counts"] and len(s["pixel_box"]) == 4 for s in segments)

    planes = get(api, "/v1/maps/scene/planes")["data"]
    table = [p for p in planes if not p["is_floor"]]
    assert len(table) == 1 and table[0]["height"] == pytest.approx(0.75, abs=0.01)
    x, y = table[0]["anchor"]  # where the table is at that height: on it
    assert 1.8 <= x <= 3.2 and 1.55 <= y <= 2.45
    region = api.http.put(
        "/v1/maps/scene/regions/kitchen table",
        headers=api.headers("operator"),
        json={"polygon": [[1.8, 1.55], [3.2, 1.55], [3.2, 2.45], [1.8, 2.45]]},
    )
    assert region.status_code == 200
    assert get(api, f"/v1/instances/{iid}/last-seen")["region"] == "kitchen table"
    objects = get(api, "/v1/maps/scene/objects", at="2026-12-14T09:00:05Z")
    assert objects["count"] == 2 and all(
        o["sighting"]["frame_id"] == "box_0" for o in objects["data"]
    )
    none_yet = get(api, "/v1/maps/scene/objects", at="2026-12-14T08:00:00Z")
    assert none_yet["count"] == 0
    boxed = get(api, "/v1/maps/scene/objects", bbox="0,0,1,1")
    assert boxed["count"] == 0
    quiet = get(api, "/v1/maps/scene/changes", **{"from": "2026-12-14T09:00:05Z"})
    assert quiet["count"] == 0  # nothing moved


@pytest.mark.parametrize("occlusion", [True, False])
def test_a_removed_box_disappeared_and_a_hidden_one_did_not(api, monkeypatch, occlusion):
    """An hour later the same eye sees box 1's place empty, and box 2's place behind a green
    block put in front of it: box 1 disappeared, the block appeared, and box 2 is not said
    to be gone, since the frame's depth there is the block's (``models.depth_grid.saw_empty``);
    judged by the camera's field of view alone it would be. Another hour on, box 1 does not
    disappear again; the boxes, first seen in the map's first frames, never appeared; and
    a frame stamped at a window's start is in it, one at its end is not."""
    if not occlusion:
        monkeypatch.setattr("service.store.frames.decode_depth_grid", lambda doc: None)
    block = {"shape": "box", "size": [0.25, 0.25, 0.45],
             "appearance": {"kind": "solid", "colors": [[40, 160, 60]]}}  # fmt: skip
    world = table_world({"box": BOX, "block": block})
    post_views(api, world, {1: (0, 2.2, 1.8, 10.0), 2: (0, 2.85, 2.25, 80.0)}, "before")
    post_shot(api, render(world, {3: (1, 3.0, 2.3, 0.0)}, eye=EYES[0], seed=5), "after", 3600)
    post_shot(api, render(world, {3: (1, 3.0, 2.3, 0.0)}, eye=EYES[0], seed=6), "later", 7200)
    assert process_all(api) == 4
    instances = get(api, "/v1/instances", map_id="scene")["data"]
    at = {round(i["last_seen"]["position"]["x"], 1): i["instance_id"] for i in instances}
    assert set(at) == {2.2, 2.9, 3.0}, at
    window = {"from": "2026-12-14T09:30:00Z", "to": "2026-12-14T10:30:00Z"}
    changes = get(api, "/v1/maps/scene/changes", **window)["data"]
    found = sorted((c["kind"], c["instance_id"]) for c in changes)
    expected = [("appeared", at[3.0]), ("disappeared", at[2.2])]
    if not occlusion:
        expected.append(("disappeared", at[2.9]))
    assert found == sorted(expected)
    # the window is [from, to): the frame stamped 10:00:00 is in the window that starts
    # then, not in the one that ends then
    starting = {"from": "2026-12-14T10:00:00Z", "to": "2026-12-14T11:00:00Z"}
    changes = get(api, "/v1/maps/scene/changes", **starting)["data"]
    assert sorted((c["kind"], c["instance_id"]) for c in changes) == sorted(expected)
    ending = {"from": "2026-12-14T09:30:00Z", "to": "2026-12-14T10:00:00Z"}
    assert get(api, "/v1/maps/scene/changes", **ending)["count"] == 0
    # the map's first frames: both boxes are first seen, but no frame had seen their places
    # empty before, so they did not appear
    first = {"from": "2026-12-14T08:59:59Z", "to": "2026-12-14T09:00:02Z"}
    assert get(api, "/v1/maps/scene/changes", **first)["count"] == 0
    # an hour on, the block is still there and box 1 was gone already: nothing changed
    assert get(api, "/v1/maps/scene/changes", **{"from": "2026-12-14T10:30:00Z"})["count"] == 0


@pytest.mark.parametrize("views", [1, 2])
def test_a_box_seen_in_one_frame_that_no_other_had_in_sight_can_still_disappear(api, views):
    """A box seen in one frame (or two) and its place seen empty an hour later: it
    disappeared. The rule against one-segment noise (``service.queries.noise``) needs a
    later frame that had the place in sight; here none did."""
    world = table_world({"box": BOX})
    for i in range(views):
        shot = render(world, {1: (0, 2.2, 1.8, 10.0)}, eye=EYES[i], seed=i)
        post_shot(api, shot, f"box_{i}", seconds=i)
    post_shot(api, render(world, {}, eye=EYES[0], seed=5), "empty", 3600)
    assert process_all(api) == views + 1
    instances = get(api, "/v1/instances", map_id="scene")["data"]
    assert [i["sightings"] for i in instances] == [views]
    window = {"from": "2026-12-14T09:30:00Z", "to": "2026-12-14T10:30:00Z"}
    changes = get(api, "/v1/maps/scene/changes", **window)["data"]
    assert [(c["kind"], c["instance_id"]) for c in changes] == [
        ("disappeared", instances[0]["instance_id"])
    ]


@pytest.mark.parametrize("looks", [5, 0])
def test_a_moved_box_of_a_new_class_is_still_a_move(api, monkeypatch, looks):
    """The box moved 80 cm between two visits. With VFH's F set so strict that no two views
    pass it, its new instance is a new class; but the new views were scored against the
    old ones as a class pair and passed the histogram and dimension tests, so the old
    instance moved (``WorldQueries._alike``). Without that look it just disappeared."""
    monkeypatch.setattr("service.queries.MOVE_LOOKS", looks)
    r = api.http.put(
        "/v1/maps/scene/settings", headers=api.headers("admin"), json={"vfh_threshold": 1.0}
    )
    assert r.status_code == 200, r.text
    world = table_world({"box": BOX})
    post_views(api, world, {1: (0, 2.2, 1.8, 10.0)}, "old")
    post_views(api, world, {1: (0, 2.9, 2.2, 10.0)}, "new", seed=4, seconds=3600)
    assert process_all(api) == 4
    instances = get(api, "/v1/instances", map_id="scene")["data"]
    assert len(instances) == 2 and len({i["class_id"] for i in instances}) == 2, instances
    at = {round(i["last_seen"]["position"]["x"], 1): i["instance_id"] for i in instances}
    window = {"from": "2026-12-14T09:30:00Z", "to": "2026-12-14T10:30:00Z"}
    changes = get(api, "/v1/maps/scene/changes", **window)["data"]
    kinds = {c["kind"]: c for c in changes}
    if looks:
        assert [c["kind"] for c in changes] == ["moved"], changes
        assert kinds["moved"]["instance_id"] == at[2.2]
        assert kinds["moved"]["new_instance_id"] == at[2.9]
    else:
        assert "moved" not in kinds and kinds["disappeared"]["instance_id"] == at[2.2], changes


def test_unknown_ids_and_bad_parameters(api):
    for path in (
        "/v1/instances/999",
        "/v1/classes/999/last-seen",
        "/v1/segments/nope",
        "/v1/frames/nope/segments",
        "/v1/maps/nowhere/objects",
    ):
        r = api.http.get(path, headers=api.headers("operator"))
        assert r.status_code == 404, path
        assert r.json()["error"]["code"] == "not_found"
    assert get(api, "/v1/instances")["data"] == [] and get(api, "/v1/classes")["count"] == 0
    r = api.http.get("/v1/maps/x/changes", headers=api.headers("operator"))
    assert r.status_code in (404, 422)
    bad = api.http.get(
        "/v1/instances/1/history", headers=api.headers("operator"), params={"from": "yesterday"}
    )
    assert bad.status_code in (404, 422)
    r = api.http.put(
        "/v1/maps/m/regions/t", headers=api.headers("operator"), json={"polygon": [[0, 0], [1, 1]]}
    )
    assert r.status_code == 422 and r.json()["error"]["field"] == "polygon"
    square = {"polygon": [[0, 0], [1, 0], [1, 1]]}
    for name in (" table", "table "):
        r = api.http.put(f"/v1/maps/m/regions/{name}", headers=api.headers("operator"), json=square)
        assert r.status_code == 422, name
    r = api.http.get("/v1/instances", headers=api.headers("robot"))
    assert r.status_code == 403


@pytest.mark.parametrize(
    ("path", "params", "field"),
    [
        ("/v1/classes", {"cursor": "99999999999999999999999"}, "cursor"),
        ("/v1/instances/1/history", {"from": "1e20"}, "from"),
        ("/v1/maps/m/objects", {"at": "1e20"}, "at"),
        ("/v1/maps/m/changes", {"from": "1e20"}, "from"),
        ("/v1/clusterings/1267826921487754067968", {}, "clustering_id"),
        ("/v1/schedules/1267826921487754067968", {}, "schedule_id"),
    ],
)
def test_numbers_beyond_range_are_422_naming_the_field(api, path, params, field):
    role = "admin" if "schedules" in path else "operator"
    made = api.http.put("/v1/maps/m/settings", headers=api.headers("admin"), json={})
    assert made.status_code == 200
    r = api.http.get(path, headers=api.headers(role), params=params)
    assert r.status_code == 422, r.text
    assert r.json()["error"]["field"] == field


@pytest.mark.parametrize(
    ("path", "params"),
    [
        ("/v1/classes", {"cursor": ""}),
        ("/v1/frames", {"cursor": ""}),
        ("/v1/jobs", {"cursor": ""}),
        ("/v1/maps/m/changes", {"from": "1e9", "to": ""}),
    ],
)
def test_empty_query_values_are_absent_as_the_schema_allows(api, path, params):
    api.http.put("/v1/maps/m/settings", headers=api.headers("admin"), json={})
    r = api.http.get(path, headers=api.headers("operator"), params=params)
    assert r.status_code == 200, r.text
