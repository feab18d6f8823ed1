"""ICP recovers a known localization error between two views of one scene."""

from __future__ import annotations

import numpy as np

from models.poses import pose_matrix
from tests.helpers.scenes import BOX, RED_MUG, render, table_world
from worker.pipeline import PipelineConfig, frame_geometry
from worker.registration import IcpParams, PreparedCloud, register

CONFIG = PipelineConfig()


def _cloud(shot, pose):
    c = shot.camera
    g = frame_geometry(
        shot.rendered.color, shot.rendered.depth_mm, 1000.0, (c.fx, c.fy, c.cx, c.cy), pose, CONFIG
    )
    pts = g.points.reshape(-1, 3)
    return pts[np.isfinite(pts).all(axis=1)]


def test_icp_recovers_a_known_pose_error():
    world = table_world({"box": BOX, "mug": RED_MUG})
    objects = {1: (0, 2.4, 1.9, 20.0), 2: (1, 2.75, 2.2, 0.0)}
    # two visits from nearby viewpoints, different sensor noise
    a = render(world, objects, eye=(3.4, 2.8, 1.45), seed=1)
    b = render(world, objects, eye=(3.2, 2.9, 1.5), seed=2)
    # frame b is reported with a 2.5 cm / -1.5 cm / 1.2 deg yaw localization error
    yaw = np.radians(1.2)
    error = pose_matrix((0.025, -0.015, 0.0), (0.0, 0.0, np.sin(yaw / 2), np.cos(yaw / 2)))
    source = _cloud(b, error @ b.pose)
    target = _cloud(a, a.pose)
    centres = np.array([[2.4, 1.9, 0.9], [2.75, 2.2, 0.8]])
    result = register(source, target, IcpParams(), centres=centres)
    assert result.accepted
    residual = result.transform @ error  # should be the identity
    angle = np.degrees(np.arccos(np.clip((np.trace(residual[:3, :3]) - 1) / 2, -1, 1)))
    moved = centres @ residual[:3, :3].T + residual[:3, 3]
    assert angle <= 0.5
    assert np.linalg.norm(moved - centres, axis=1).max() <= 0.005


def test_prepared_clouds_give_the_same_answer_and_bad_input_is_rejected():
    world = table_world({"box": BOX})
    shot = render(world, {1: (0, 2.5, 2.0, 0.0)}, eye=(3.4, 2.8, 1.45))
    cloud = _cloud(shot, shot.pose)
    params = IcpParams()
    centres = np.array([[2.5, 2.0, 0.9]])
    plain = register(cloud, cloud, params, centres=centres)
    prepared = register(
        PreparedCloud(cloud, params), PreparedCloud(cloud, params), params, centres=centres
    )
    assert np.allclose(plain.transform, prepared.transform) and plain.accepted
    assert np.allclose(plain.transform, np.eye(4), atol=1e-3)
    far = register(cloud, cloud + [5.0, 0.0, 0.0], params, centres=centres)
    assert not far.accepted and np.array_equal(far.transform, np.eye(4))
    assert params.key() == IcpParams().key() != IcpParams(max_rotation_deg=5.0).key()


def test_the_fine_stage_takes_every_nth_point_of_a_large_source_region():
    rng = np.random.default_rng(0)
    points = np.column_stack([rng.uniform(0, 2, 40000), rng.uniform(0, 2, 40000), np.zeros(40000)])
    params = IcpParams()
    prepared = PreparedCloud(points, params)
    centres = np.array([[1.0, 1.0, 0.0]])
    whole = prepared.around(1, centres, params.crop_radius_m)
    cut = prepared.around(1, centres, params.crop_radius_m, max_points=1000)
    n, m = len(whole.points), len(cut.points)
    stride = -(-n // 1000)
    assert n > 2000 and m == len(range(0, n, stride)) and m <= 1000
    assert np.array_equal(np.asarray(cut.points), np.asarray(whole.points)[::stride])
    small = prepared.around(1, centres, 0.1, max_points=1000)
    assert len(small.points) == len(prepared.around(1, centres, 0.1).points)  # all kept
    assert IcpParams(source_points=(0, 0)).key() != params.key()  # another cache entry


def test_cloud_blobs_round_trip_and_older_compressed_blobs_still_read():
    import zlib

    from worker.jobs.associate import CLOUD_TAG, decode_cloud, encode_cloud

    points = np.random.default_rng(3).uniform(-2, 2, (500, 3)).astype(np.float32)
    blob = encode_cloud(points)
    assert blob.startswith(CLOUD_TAG) and len(blob) == len(CLOUD_TAG) + 500 * 12
    assert np.array_equal(decode_cloud(blob), points)
    older = zlib.compress(points.astype("<f4").tobytes(), 1)  # as stored before the tag
    assert np.array_equal(decode_cloud(older), points)
    assert decode_cloud(encode_cloud(np.zeros((0, 3)))).shape == (0, 3)
