"""render -> TUM dataset -> import through the HTTP API: the service holds the same frames
(byte-identical images, the reported poses) and the readers handle the public layouts."""

from __future__ import annotations

import json

import numpy as np
import pytest

from api.client import Client
from sim.dataset import write_dataset
from sim.importer import LabelledScene, import_tum, read_mosd
from sim.tum import SequenceError, interpolate_pose, read_camera, read_poses, read_sequence
from sim.world import load_world
from tests.helpers.live import serve

DATA = __import__("pathlib").Path(__file__).resolve().parents[1] / "data"


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    out = tmp_path_factory.mktemp("tiny")
    world = load_world("tiny")
    gt = write_dataset(world, out, camera=world.camera.scaled(320, 240))
    return out, gt


def test_rendered_dataset_has_the_tum_layout(dataset):
    out, gt = dataset
    frames = list(read_sequence(out))
    assert len(frames) == len(gt["frames"]) == 8
    camera = read_camera(out)
    assert (camera.width, camera.height, camera.depth_scale) == (320, 240, 1000.0)
    world = json.loads((out / "world.json").read_text())
    assert world["changes"] and world["placements"] and len(world["objects"]) == 6
    ids = __import__("cv2").imread(str(out / "gt" / (frames[0].rgb.stem + ".png")), -1)
    assert ids.dtype == np.uint16 and set(np.unique(ids)) - {0} <= {
        o["object_id"] for o in world["objects"]
    }


def test_import_round_trip_through_the_api(api, dataset):
    out, _ = dataset
    frames = list(read_sequence(out))  # localization.txt: the poses the robot reported
    with serve(api.http.app) as url:
        with Client(url, api.keys["robot"]) as robot:
            accepted = import_tum(out, robot, robot_id="sim", map_id="tiny")
            again = import_tum(out, robot, robot_id="sim", map_id="tiny")  # idempotent re-run
        assert [a.model_dump() for a in again] == [a.model_dump() for a in accepted]
        with Client(url, api.keys["operator"]) as op:
            stored = op.list_frames(map_id="tiny")
            assert len(stored) == len(frames) == len(accepted)
            for frame, a in zip(frames, accepted, strict=True):
                assert op.get_frame_color(a.frame_id) == frame.rgb.read_bytes()
                assert op.get_frame_depth(a.frame_id) == frame.depth.read_bytes()
                got = op.get_frame(a.frame_id)
                p = got.pose.position
                assert np.allclose([p.x, p.y, p.z], frame.pose[:3, 3], atol=1e-6)
                assert got.stamp.timestamp() == pytest.approx(frame.stamp, abs=1e-3)


def test_kitchen_excerpt_and_mosd_readers():
    frames = list(read_sequence(DATA / "kitchen"))
    assert len(frames) == 12
    cam = read_camera(DATA / "kitchen")
    assert (cam.fx, cam.cx, cam.depth_scale) == (585.0, 320.0, 1000.0)
    assert cam.depth_registered is False  # 7-Scenes: raw Kinect depth
    scenes = list(read_mosd(DATA / "mosd"))
    assert [s.name for s in scenes] == ["learn0", "learn1", "learn2", "learn3"]
    assert all(len(s.object_masks()) >= 1 for s in scenes)


def test_mosd_parts_that_touch_are_one_object():
    """Labels with one tens digit are parts of one object: a mug's body 30 and rim 31
    touching are one object; 40 and 41 apart (an occluder between) are two visible pieces,
    one whole object; 20 touching 30 stays another object."""
    labels = np.zeros((40, 60), np.uint16)
    labels[5:15, 5:20] = 20
    labels[15:25, 5:20] = 30  # touches 20: a different object
    labels[25:30, 5:20] = 31  # touches 30: its rim
    labels[5:15, 30:35] = 40
    labels[5:15, 45:50] = 41  # 10 px away from 40
    scene = LabelledScene("x", b"", b"", labels, {})
    assert sorted(scene.part_masks()) == [20, 30, 31, 40, 41]
    objects = scene.object_masks()
    assert sorted(objects) == [20, 30, 40, 41]
    assert objects[30].sum() == 150 + 75
    whole = scene.object_masks(join_hidden=True)
    assert sorted(whole) == [20, 30, 40]
    assert whole[40].sum() == 100


def test_pose_interpolation_and_association(tmp_path):
    (tmp_path / "rgb.txt").write_text("# t f\n1.000 rgb/a.png\n1.500 rgb/b.png\n3.000 rgb/c.png\n")
    (tmp_path / "depth.txt").write_text("1.010 depth/a.png\n1.530 depth/b.png\n3.001 depth/c.png\n")
    (tmp_path / "groundtruth.txt").write_text(
        "0.75 0 0 0 0 0 0 1\n1.25 2 0 0 0 0 0.7071068 0.7071068\n"
    )
    frames = list(read_sequence(tmp_path))  # b: 30 ms from its depth; c: after the poses
    assert [f.stamp for f in frames] == [1.0]
    pose = frames[0].pose
    assert np.allclose(pose[:3, 3], [1.0, 0.0, 0.0])  # halfway between 0.75 and 1.25
    yaw = np.degrees(np.arctan2(pose[1, 0], pose[0, 0]))
    assert yaw == pytest.approx(45.0)  # halfway through the 90 degree turn
    stamps, pos, quats = read_poses(tmp_path / "groundtruth.txt")
    assert interpolate_pose(stamps, pos, quats, 5.0) is None


def test_missing_intrinsics_is_a_clear_error(tmp_path):
    with pytest.raises(SequenceError, match="intrinsics"):
        read_camera(tmp_path)
    assert read_camera(tmp_path, intrinsics="500,500,320,240").depth_scale == 5000.0
    freiburg = tmp_path / "rgbd_dataset_freiburg1_xyz"
    freiburg.mkdir()
    assert read_camera(freiburg).fx == pytest.approx(517.3)


def test_depth_is_reprojected_into_the_colour_camera(dataset):
    """A wall 2 m away seen by the depth camera: in the colour camera (3.1 cm to the side,
    shorter focal length) it is still 2 m away, covers a smaller part of the image, and
    its pixel (u, v) lands where the pinhole model puts it; nearer readings win."""
    from sim.registration import DepthToColor, color_pose, register_depth

    cal = DepthToColor(527.2, 527.2, 322.8, 238.1, (0.031, 0.0, 0.0))
    depth = np.full((480, 640), 2000, np.uint16)
    depth[:, :5] = 0
    out = register_depth(depth, (585.0, 585.0, 320.0, 240.0), 1000.0, cal)
    assert set(np.unique(out)) == {0, 2000}
    cols = np.flatnonzero(out[240] > 0)
    # depth column 5 (x = (5 - 320) * 2 / 585 m) lands at cx + f (x - 0.031) / 2
    x5 = (5 - 320) * 2.0 / 585.0
    assert cols.min() == round(322.8 + 527.2 * (x5 - 0.031) / 2.0)
    assert cols.max() == round(322.8 + 527.2 * ((639 - 320) * 2.0 / 585.0 - 0.031) / 2.0)
    assert (out[240, cols.min() : cols.max() + 1] > 0).all()  # shrinking leaves no holes
    # a nearer box in front of the wall wins where both land
    depth[200:280, 300:340] = 1000
    out = register_depth(depth, (585.0, 585.0, 320.0, 240.0), 1000.0, cal)
    u_box = round(322.8 + 527.2 * ((320 - 320) * 1.0 / 585.0 - 0.031) / 1.0)
    assert out[240, u_box] == 1000
    pose = color_pose(np.eye(4), cal)
    assert pose[:3, 3].tolist() == [0.031, 0.0, 0.0]
    with pytest.raises(ValueError, match="uint16"):
        register_depth(depth.astype(np.float32), (585.0, 585.0, 320.0, 240.0), 1000.0, cal)
    with pytest.raises(SequenceError, match="is registered to colour"):  # the simulator's are
        import_tum(dataset[0], None, robot_id="r", map_id="m", depth_to_color=cal)  # type: ignore[arg-type]
