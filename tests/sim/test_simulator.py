"""The simulator: deterministic rendering, ground truth that agrees with the geometry, the
Kinect noise model and the localization error it claims, and valid world files."""

from __future__ import annotations

import numpy as np
import pytest

from sim.meshes import object_mesh
from sim.patrol import look_at, plan_views, render_patrol
from sim.render import SessionScene
from sim.scenario import build_scenario
from sim.sensor import kinect_sigma_m
from sim.world import CameraSpec, WorldError, load_world, parse_world


@pytest.fixture(scope="module")
def tiny():
    return load_world("tiny")


def test_same_seed_renders_identical_frames(tiny):
    a = [f.rendered for _, f in zip(range(2), render_patrol(tiny), strict=False)]
    b = [f.rendered for _, f in zip(range(2), render_patrol(tiny), strict=False)]
    for x, y in zip(a, b, strict=True):
        assert np.array_equal(x.color, y.color)
        assert np.array_equal(x.depth_mm, y.depth_mm)
        assert np.array_equal(x.object_ids, y.object_ids)
    other = parse_world({**_tiny_raw(), "seed": 8})
    assert build_scenario(other).sessions[0] != build_scenario(tiny).sessions[0]


def _tiny_raw():
    import tomllib

    from sim.world import WORLDS_DIR

    return tomllib.loads((WORLDS_DIR / "tiny.toml").read_text())


def test_instance_ids_agree_with_the_object_geometry(tiny):
    scenario = build_scenario(tiny)
    frame = next(iter(render_patrol(tiny, scenario=scenario)))
    cam, pose = frame.camera, frame.view.true_pose
    ids, depth = frame.rendered.object_ids, frame.rendered.true_depth_m
    placements = scenario.sessions[0]
    classes = {o.object_id: tiny.classes[o.class_index] for o in scenario.objects}
    visible = [int(i) for i in np.unique(ids) if i]
    assert visible  # the tiny patrol looks at its objects
    for oid in visible:
        v, u = np.nonzero(ids == oid)
        z = depth[v, u]
        cam_pts = np.stack([(u - cam.cx) * z / cam.fx, (v - cam.cy) * z / cam.fy, z], axis=1)
        pts = cam_pts @ pose[:3, :3].T + pose[:3, 3]
        p = placements[oid]
        verts, _ = object_mesh(classes[oid].shape, classes[oid].size)
        c, s = np.cos(np.radians(p.yaw_deg)), np.sin(np.radians(p.yaw_deg))
        local = (pts - [p.x, p.y, p.z]) @ np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
        assert (local >= verts.min(axis=0) - 0.005).all() and (
            local <= verts.max(axis=0) + 0.005
        ).all()
    # every pixel on an object's footprint column above the table that is not labelled is
    # something else (furniture or another object), never unlabelled empty space
    assert (ids[np.isinf(depth)] == 0).all()


def _wall_scene(distance: float):
    world = parse_world({
        "name": "wall", "seed": 1, "sessions": 1,
        "rooms": [{"name": "r", "x": 0.0, "y": 0.0, "width": 8.0, "depth": 4.0}],
        "furniture": [{"name": "t", "kind": "table", "room": "r", "x": 7.0, "y": 3.5,
                       "width": 0.5, "depth": 0.5, "height": 0.7}],
        "classes": [{"name": "c", "shape": "box", "size": [0.1, 0.1, 0.1], "instances": 1,
                     "appearance": {"kind": "solid", "colors": [[100, 100, 100]]}}],
    })  # fmt: skip
    scene = SessionScene(world, {}, {}, 0)
    eye = np.array([8.0 - distance, 2.0, 1.2])  # facing the wall x = 8 head on
    pose = look_at(eye, eye + [1.0, 0.0, 0.0])
    camera = CameraSpec(160, 120, 131.25, 131.25, 79.5, 59.5)
    return scene, pose, camera


@pytest.mark.parametrize("distance", [1.0, 3.0])
def test_depth_noise_matches_the_kinect_model(distance):
    scene, pose, camera = _wall_scene(distance)
    errors = []
    for seed in range(6):
        r = scene.render(pose, camera, np.random.default_rng(seed))
        ok = r.depth_mm > 0
        centre = np.zeros_like(ok)
        centre[30:90, 40:120] = True  # near the optical axis: incidence ~ 0
        errors.append(r.depth_mm[ok & centre] / 1000.0 - r.true_depth_m[ok & centre])
    err = np.concatenate(errors)
    quantisation = 0.001 / np.sqrt(12)
    model = np.sqrt(kinect_sigma_m(distance) ** 2 + quantisation**2)
    assert err.std() == pytest.approx(model, rel=0.2)
    assert abs(err.mean()) < 0.2 * model


def test_localization_error_has_the_configured_spread():
    world = load_world("office")
    views = plan_views(world)
    dxy = np.array([v.reported_pose[:2, 3] - v.true_pose[:2, 3] for v in views]).reshape(-1)
    yaw = []
    for v in views:
        delta = v.reported_pose[:3, :3] @ v.true_pose[:3, :3].T
        yaw.append(np.degrees(np.arctan2(delta[1, 0], delta[0, 0])))
    assert len(views) > 150
    assert dxy.std() == pytest.approx(world.robot.position_noise_m, rel=0.2)
    assert np.std(yaw) == pytest.approx(world.robot.yaw_noise_deg, rel=0.2)
    dz = [v.reported_pose[2, 3] - v.true_pose[2, 3] for v in views]
    assert np.allclose(dz, 0.0)  # a 2-D localizer knows the camera height


def test_worlds_have_what_they_promise():
    office = load_world("office")
    scenario = build_scenario(office)
    assert len(office.rooms) == 4 and len(office.surfaces()) == 12
    assert len(scenario.objects) == 58 and len(office.classes) == 20 and office.sessions == 5
    assert all(1 <= c.instances <= 6 for c in office.classes)
    assert any(c["moved"] for c in scenario.changes) and any(
        c["disappeared"] for c in scenario.changes
    )
    heights = {round(s.height, 2) for s in office.surfaces()}
    assert min(heights) <= 0.45 and max(heights) >= 0.9
    tiny = load_world("tiny")
    assert len(build_scenario(tiny).objects) == 6 and len(tiny.classes) == 3
    warehouse = load_world("warehouse-shelves")
    assert max(c.instances for c in warehouse.classes) == 6 and len(warehouse.surfaces()) >= 18


SOLID = {"kind": "solid", "colors": [[1, 2, 3]]}


@pytest.mark.parametrize(
    ("change", "key"),
    [
        ({"classes": [{"name": "x", "shape": "blob", "size": [1, 1, 1], "instances": 1,
                       "appearance": SOLID}]}, "classes[0].shape"),
        ({"classes": [{"name": "x", "shape": "box", "size": [1, 1, 1], "instances": 9,
                       "appearance": SOLID}]}, "classes[0].instances"),
        ({"furniture": [{"name": "f", "kind": "table", "room": "nowhere", "x": 0, "y": 0,
                         "width": 1, "depth": 1, "height": 0.7}]}, "furniture[0].room"),
        ({"rooms": [{"name": "r", "x": 0, "y": 0, "width": -1, "depth": 1}]}, "rooms[0].width"),
    ],
)  # fmt: skip
def test_world_errors_name_their_key(change, key):
    raw = {**_tiny_raw(), **change}
    with pytest.raises(WorldError) as err:
        parse_world(raw)
    assert err.value.key == key


def test_unknown_world_name():
    with pytest.raises(WorldError, match="known world"):
        load_world("atlantis")


def test_rendered_uploads_are_the_frames_a_live_patrol_posts(tiny):
    """The benchmark renders first: the same meta, images and truth as rendering live."""
    from service.images import decode_color, decode_depth
    from sim.robot import encoded, frame_truth, render_uploads

    uploads = list(render_uploads(tiny, map_id="m", limit=2))
    live = [f for _, f in zip(range(2), render_patrol(tiny), strict=False)]
    assert len(uploads) == 2
    for item, frame in zip(uploads, live, strict=True):
        meta, color, depth = encoded(frame, "m")
        assert item.meta == meta and item.meta["frame_id"] == f"m-{frame.view.frame_id}"
        assert item.color_png == color and item.depth_png == depth
        assert np.array_equal(decode_color(item.color_png)[0], frame.rendered.color)
        assert np.array_equal(decode_depth(item.depth_png), frame.rendered.depth_mm)
        assert item.truth.frame_id == frame_truth(frame).frame_id
        assert np.array_equal(item.truth.object_ids, frame.rendered.object_ids)


def _arranged_raw(items, **extra):
    raw = _tiny_raw()
    raw["arrangements"] = [{"surface": "table", "items": items, **extra}]
    return raw


def test_arranged_objects_stand_where_they_are_put_and_on_each_other():
    world = parse_world(_arranged_raw([
        {"class": "cereal box", "dx": 0.1, "dy": 0.0, "yaw_deg": 90.0},
        {"class": "green can", "dx": 0.1, "dy": 0.0, "on": 0},
        {"class": "green can", "dx": -0.2, "dy": 0.1},
    ]))  # fmt: skip
    scenario = build_scenario(world)
    table = next(s for s in world.surfaces() if s.id == "table")
    box_height = next(c.size[2] for c in world.classes if c.name == "cereal box")
    first = scenario.sessions[0]
    by_class = {o.object_id: o.class_name for o in scenario.objects}
    box = next(p for oid, p in first.items() if by_class[oid] == "cereal box")
    cans = sorted((p for oid, p in first.items() if by_class[oid] == "green can"),
                  key=lambda p: p.z)  # fmt: skip
    assert (box.x, box.y, box.z) == pytest.approx((table.x + 0.1, table.y, table.height))
    assert cans[1].z == pytest.approx(table.height + box_height)  # on the box
    assert (cans[1].x, cans[1].y) == pytest.approx((box.x, box.y))
    # nothing arranged moves, whatever the dynamics
    for session in scenario.sessions[1:]:
        for oid in (o for o, p in first.items() if p in (box, *cans)):
            assert session[oid] == first[oid]


@pytest.mark.parametrize(("items", "key"), [
    ([{"class": "green can", "dx": 0, "dy": 0, "on": 0}], "arrangements[0].items[0].on"),
    ([{"class": "nosuch", "dx": 0, "dy": 0}], "arrangements[0].items[0].class"),
    ([{"class": "green can", "dx": 0, "dy": 0}] * 3, "arrangements[0].items[2].class"),
])  # fmt: skip
def test_bad_arrangements_name_their_key(items, key):
    with pytest.raises(WorldError) as err:
        parse_world(_arranged_raw(items))
    assert err.value.key == key
    with pytest.raises(WorldError, match="unknown surface"):
        parse_world({**_arranged_raw(items[:1]), "arrangements": [
            {"surface": "nosuch", "items": [{"class": "green can", "dx": 0, "dy": 0}]}]})


def test_the_clutter_world_stacks_boxes_and_lines_up_cans():
    world = load_world("clutter")
    scenario = build_scenario(world)
    first = scenario.sessions[0]
    assert len(first) == len(scenario.objects)  # everything placed
    heights = sorted({round(p.z, 3) for p in first.values()})
    assert len(heights) >= 5  # on tables of two heights and up to three boxes high
    frame = next(iter(render_patrol(world, scenario=scenario)))
    assert len(np.unique(frame.rendered.object_ids)) >= 4  # a stack and its neighbours
