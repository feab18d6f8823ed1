"""Every bad input to POST /v1/frames: 4xx naming the field, and nothing stored."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from models.keys import Role
from tests.conftest import collection_counts
from tests.helpers import frames as f

GOOD_COLOR = f.color_png()
GOOD_DEPTH = f.depth_png()


def _meta(**over):
    return f.meta(**over)


def _pose(position=None, orientation=None):
    pose = f.meta()["pose"]
    if position is not None:
        pose["position"] = position
    if orientation is not None:
        pose["orientation"] = orientation
    return pose


def _intr(**over):
    intr = dict(f.meta()["intrinsics"])
    intr.update(over)
    return intr


def _png8_depth() -> bytes:
    return cv2.imencode(".png", np.full((f.HEIGHT, f.WIDTH), 200, np.uint8))[1].tobytes()


def _gray_color() -> bytes:
    return cv2.imencode(".png", np.zeros((f.HEIGHT, f.WIDTH), np.uint8))[1].tobytes()


def _jpeg_depth() -> bytes:
    return cv2.imencode(".jpg", np.zeros((f.HEIGHT, f.WIDTH, 3), np.uint8))[1].tobytes()


def _chunks(data: bytes) -> list[tuple[int, bytes]]:
    """(offset, type) of each chunk of a PNG."""
    out, pos = [], 8
    while pos < len(data):
        length = int.from_bytes(data[pos : pos + 4], "big")
        out.append((pos, data[pos + 4 : pos + 8]))
        pos += 12 + length
    return out


def _damaged_idat(*, fix_crc: bool) -> bytes:
    """GOOD_COLOR with a byte of its image data changed: its CRC then fails, unless
    ``fix_crc`` writes the CRC of the changed data (an encoder's bug, not the line's)."""
    import zlib

    data = bytearray(GOOD_COLOR)
    pos = next(p for p, kind in _chunks(GOOD_COLOR) if kind == b"IDAT")
    length = int.from_bytes(data[pos : pos + 4], "big")
    data[pos + 8 : pos + 8 + length] = b"\xff" * length  # not a deflate stream
    if fix_crc:
        crc = zlib.crc32(bytes(data[pos + 4 : pos + 8 + length]))
        data[pos + 8 + length : pos + 12 + length] = crc.to_bytes(4, "big")
    return bytes(data)


def _png(width: int, height: int, color_type: int, rows: list[bytes], extra=()) -> bytes:
    """A PNG written chunk by chunk (8-bit, filter 0), with ``extra`` (type, data) chunks
    before its image data."""
    import struct
    import zlib

    def chunk(kind: bytes, data: bytes) -> bytes:
        crc = struct.pack(">I", zlib.crc32(kind + data))
        return struct.pack(">I", len(data)) + kind + data + crc

    header = struct.pack(">IIBBBBB", width, height, 8, color_type, 0, 0, 0)
    body = zlib.compress(b"".join(b"\x00" + r for r in rows))
    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", header)
            + b"".join(chunk(k, d) for k, d in extra) + chunk(b"IDAT", body)
            + chunk(b"IEND", b""))  # fmt: skip


def _rgb_with_transparency() -> bytes:
    """RGB with a tRNS chunk: OpenCV decodes it with an alpha channel, 4 channels."""
    rows = [bytes(3 * f.WIDTH)] * f.HEIGHT
    return _png(f.WIDTH, f.HEIGHT, 2, rows, [(b"tRNS", bytes(6))])


def _palette_color() -> bytes:
    """A palette PNG: OpenCV expands it to RGB, so it is a colour image."""
    rows = [bytes([k % 16] * f.WIDTH) for k in range(f.HEIGHT)]
    return _png(f.WIDTH, f.HEIGHT, 3, rows, [(b"PLTE", bytes(range(48)))])


def _rgba_color() -> bytes:
    return cv2.imencode(".png", np.zeros((f.HEIGHT, f.WIDTH, 4), np.uint8))[1].tobytes()


def _color16() -> bytes:
    return cv2.imencode(".png", np.zeros((f.HEIGHT, f.WIDTH, 3), np.uint16))[1].tobytes()


def _jpeg_claiming(width: int, height: int) -> bytes:
    """A small JPEG whose frame header claims another size (a decompression bomb's
    header: decoding it would allocate width x height pixels)."""
    data = bytearray(cv2.imencode(".jpg", np.zeros((8, 8, 3), np.uint8))[1].tobytes())
    sof = data.index(b"\xff\xc0")
    data[sof + 5 : sof + 9] = height.to_bytes(2, "big") + width.to_bytes(2, "big")
    return bytes(data)


def _png_claiming(width: int, height: int) -> bytes:
    data = bytearray(GOOD_COLOR)
    data[16:24] = width.to_bytes(4, "big") + height.to_bytes(4, "big")
    return bytes(data)


def _no_intrinsics():
    meta = _meta()
    del meta["intrinsics"]
    return meta


CASES = {
    "meta not json": ("{not json", GOOD_COLOR, GOOD_DEPTH, 422, "meta"),
    "meta not an object": ("[1, 2]", GOOD_COLOR, GOOD_DEPTH, 422, "meta"),
    "truncated color png": (_meta(), GOOD_COLOR[:-40], GOOD_DEPTH, 422, "color"),
    "color not an image": (_meta(), b"hello world" * 10, GOOD_DEPTH, 422, "color"),
    "jpeg bomb over the side limit": (_meta(), _jpeg_claiming(16000, 16000), GOOD_DEPTH, 422,
                                      "color"),
    "png over the pixel limit": (_meta(), _png_claiming(8192, 8192), GOOD_DEPTH, 422, "color"),
    "depth png over the pixel limit": (_meta(), GOOD_COLOR, _png_claiming(5000, 3000), 422,
                                       "depth"),
    "stamp beyond the datetime range": (_meta(stamp=1e20), GOOD_COLOR, GOOD_DEPTH, 422,
                                        "meta.stamp"),
    "integer stamp beyond any float": (_meta(stamp=10**30), GOOD_COLOR, GOOD_DEPTH, 422,
                                       "meta.stamp"),
    "grayscale color": (_meta(), _gray_color(), GOOD_DEPTH, 422, "color"),
    "rgba color": (_meta(), _rgba_color(), GOOD_DEPTH, 422, "color"),
    "rgb color with a transparent colour": (_meta(), _rgb_with_transparency(), GOOD_DEPTH, 422,
                                            "color"),
    "16-bit color": (_meta(), _color16(), GOOD_DEPTH, 422, "color"),
    "color png damaged on the way (CRC)": (_meta(), _damaged_idat(fix_crc=False), GOOD_DEPTH,
                                           422, "color"),
    "8-bit depth": (_meta(), GOOD_COLOR, _png8_depth(), 422, "depth"),
    "jpeg depth": (_meta(), GOOD_COLOR, _jpeg_depth(), 422, "depth"),
    "truncated depth png": (_meta(), GOOD_COLOR, GOOD_DEPTH[: len(GOOD_DEPTH) // 2], 422, "depth"),
    "color/depth size mismatch": (_meta(), GOOD_COLOR, f.depth_png(32, 24), 422, "depth"),
    "intrinsics/image size mismatch": (
        _meta(intrinsics=_intr(width=80, cx=40.0)),
        GOOD_COLOR,
        GOOD_DEPTH,
        422,
        "meta.intrinsics.width",
    ),
    "non-unit quaternion": (
        _meta(pose=_pose(orientation={"x": 0, "y": 0, "z": 0.5, "w": 1})),
        GOOD_COLOR,
        GOOD_DEPTH,
        422,
        "meta.pose.orientation",
    ),
    "NaN in pose": (
        _meta(pose=_pose(position={"x": float("nan"), "y": 0, "z": 0})),
        GOOD_COLOR,
        GOOD_DEPTH,
        422,
        "meta.pose.position.x",
    ),
    "infinite z in pose": (
        _meta(pose=_pose(position={"x": 0, "y": 0, "z": float("inf")})),
        GOOD_COLOR,
        GOOD_DEPTH,
        422,
        "meta.pose.position.z",
    ),
    "missing intrinsics": (_no_intrinsics(), GOOD_COLOR, GOOD_DEPTH, 422, "meta.intrinsics"),
    "negative focal length": (
        _meta(intrinsics=_intr(fx=-50.0)),
        GOOD_COLOR,
        GOOD_DEPTH,
        422,
        "meta.intrinsics.fx",
    ),
    "principal point outside image": (
        _meta(intrinsics=_intr(cx=500.0)),
        GOOD_COLOR,
        GOOD_DEPTH,
        422,
        "meta.intrinsics",
    ),
    "stamp without offset": (
        _meta(stamp="2026-12-14T10:31:07"),
        GOOD_COLOR,
        GOOD_DEPTH,
        422,
        "meta.stamp",
    ),
    "stamp in milliseconds": (_meta(stamp=1.7e12), GOOD_COLOR, GOOD_DEPTH, 422, "meta.stamp"),
    "unknown meta field": (_meta(colour="red"), GOOD_COLOR, GOOD_DEPTH, 422, "meta.colour"),
    "bad frame_id": (_meta(frame_id="../etc"), GOOD_COLOR, GOOD_DEPTH, 422, "meta.frame_id"),
    "missing robot_id": (
        {k: v for k, v in _meta().items() if k != "robot_id"},
        GOOD_COLOR,
        GOOD_DEPTH,
        422,
        "meta.robot_id",
    ),
    "zero depth_scale": (_meta(depth_scale=0), GOOD_COLOR, GOOD_DEPTH, 422, "meta.depth_scale"),
    "short covariance": (
        _meta(pose_covariance=[0.0] * 35),
        GOOD_COLOR,
        GOOD_DEPTH,
        422,
        "meta.pose_covariance",
    ),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_bad_frame_is_rejected_and_nothing_stored(api, case):
    meta, color, depth, status, field = CASES[case]
    before = collection_counts(api.ctx.store.db)
    response = api.http.post(
        "/v1/frames", headers=api.headers("robot"), **f.multipart(meta, color, depth)
    )
    assert response.status_code == status, response.text
    error = response.json()["error"]
    assert error["field"] == field, error
    assert error["message"]
    assert collection_counts(api.ctx.store.db) == before


def _post_raw(api, role, files, data=None):
    return api.http.post("/v1/frames", headers=api.headers(role), files=files, data=data or {})


@pytest.mark.parametrize("missing", ["meta", "color", "depth"])
def test_missing_part(api, missing):
    parts = f.multipart(_meta(), GOOD_COLOR, GOOD_DEPTH)
    data, files = dict(parts["data"]), dict(parts["files"])
    (data if missing == "meta" else files).pop(missing)
    before = collection_counts(api.ctx.store.db)
    response = _post_raw(api, "robot", files, data)
    assert response.status_code == 422 and response.json()["error"]["field"] == missing
    assert collection_counts(api.ctx.store.db) == before


@pytest.mark.parametrize("part", ["meta", "color", "depth"])
def test_a_part_given_twice_is_refused(api, part):
    # (None, text): a plain form field, as the meta part is
    files = [("meta", (None, json.dumps(_meta()))),
             ("color", ("c.png", GOOD_COLOR, "image/png")),
             ("depth", ("d.png", GOOD_DEPTH, "image/png"))]  # fmt: skip
    second = {"meta": (None, json.dumps(_meta(frame_id="other"))),
              "color": ("x.png", GOOD_COLOR, "image/png"),
              "depth": ("x.png", GOOD_DEPTH, "image/png")}  # fmt: skip
    files.append((part, second[part]))
    before = collection_counts(api.ctx.store.db)
    response = api.http.post("/v1/frames", headers=api.headers("robot"), files=files)
    assert response.status_code == 422, response.text
    assert response.json()["error"]["field"] == part
    assert collection_counts(api.ctx.store.db) == before


def test_the_pixel_limit_is_read_from_the_header_and_configurable(api):
    from models.images import image_size

    assert image_size(_jpeg_claiming(16000, 12000), "jpeg") == (16000, 12000)
    assert image_size(GOOD_COLOR, "png") == (f.WIDTH, f.HEIGHT)
    api.ctx.ingest.settings = api.ctx.settings.model_copy(update={"max_image_pixels": 100})
    response = api.http.post("/v1/frames", headers=api.headers("robot"),
                             **f.multipart(_meta(), GOOD_COLOR, GOOD_DEPTH))  # fmt: skip
    assert response.status_code == 422 and response.json()["error"]["field"] == "color"
    assert "OBJECTWORLD_MAX_IMAGE_PIXELS" in response.json()["error"]["message"]


def test_images_must_be_file_parts(api):
    response = api.http.post(
        "/v1/frames",
        headers=api.headers("robot"),
        data={"meta": json.dumps(_meta()), "color": "abc"},
        files={"depth": ("d.png", GOOD_DEPTH, "image/png")},
    )
    assert response.status_code == 422 and response.json()["error"]["field"] == "color"


def test_oversize_body_is_413(api):
    big = b"\x89PNG\r\n\x1a\n" + b"\x00" * (api.ctx.settings.max_body_bytes + 10)
    before = collection_counts(api.ctx.store.db)
    response = api.http.post(
        "/v1/frames", headers=api.headers("robot"), **f.multipart(_meta(), big, GOOD_DEPTH)
    )
    assert response.status_code == 413
    assert response.json()["error"] == {
        "code": "payload_too_large",
        "message": response.json()["error"]["message"],
        "field": "body",
    }
    assert collection_counts(api.ctx.store.db) == before


def test_wrong_content_type_is_415(api):
    response = api.http.post("/v1/frames", headers=api.headers("robot"), json=_meta())
    assert response.status_code == 415 and response.json()["error"]["field"] == "content-type"


def test_auth_missing_wrong_and_bound_keys(api):
    parts = f.multipart(_meta(), GOOD_COLOR, GOOD_DEPTH)
    bound, _ = api.ctx.store.keys.create(Role.ROBOT, robot_id="r2")
    before = collection_counts(api.ctx.store.db)
    assert api.http.post("/v1/frames", **parts).status_code == 401
    bad = api.http.post("/v1/frames", headers={"X-API-Key": "ow_nope"}, **parts)
    assert bad.status_code == 401 and bad.json()["error"]["field"] == "X-API-Key"
    assert api.http.post("/v1/frames", headers=api.headers("operator"), **parts).status_code == 403
    response = api.http.post("/v1/frames", headers={"X-API-Key": bound}, **parts)
    assert response.status_code == 403 and response.json()["error"]["field"] == "meta.robot_id"
    assert collection_counts(api.ctx.store.db) == before


def test_unknown_role_for_new_key_is_rejected(api):
    response = api.http.post(
        "/v1/admin/keys", headers=api.headers("admin"), json={"role": "robut", "name": "x"}
    )
    assert response.status_code == 422 and response.json()["error"]["field"] == "role"
    response = api.http.post(
        "/v1/admin/keys",
        headers=api.headers("admin"),
        json={"role": "operator", "robot_id": "r1"},
    )
    assert response.status_code == 422 and response.json()["error"]["field"] == "robot_id"


def test_every_problem_of_the_meta_is_listed(api):
    meta = _meta(depth_scale=0, pose_covariance=[0.0] * 35)
    response = api.http.post("/v1/frames", headers=api.headers("robot"),
                             **f.multipart(meta, GOOD_COLOR, GOOD_DEPTH))  # fmt: skip
    error = response.json()["error"]
    assert response.status_code == 422 and error["field"] == "meta.depth_scale"
    assert {e["field"] for e in error["errors"]} == {"meta.depth_scale", "meta.pose_covariance"}


def test_a_query_lists_every_bad_parameter(api):
    r = api.http.get("/v1/frames", headers=api.headers("operator"),
                     params={"limit": "many", "state": "sideways"})  # fmt: skip
    error = r.json()["error"]
    assert r.status_code == 422 and {e["field"] for e in error["errors"]} == {"limit", "state"}


def test_an_unreadable_multipart_body_names_its_part(api):
    big = {"meta": ("x" * (70 * 1024))}
    files = {"color": ("c.png", GOOD_COLOR, "image/png"),
             "depth": ("d.png", GOOD_DEPTH, "image/png")}  # fmt: skip
    r = api.http.post("/v1/frames", headers=api.headers("robot"), data=big, files=files)
    assert r.status_code == 400 and r.json()["error"]["field"] == "meta"
    headers = {**api.headers("robot"), "content-type": "multipart/form-data"}  # no boundary
    r = api.http.post("/v1/frames", headers=headers, content=b"--x\r\n")
    assert r.status_code == 400 and r.json()["error"]["field"] == "content-type"


def test_the_colour_is_checked_unopened_and_damage_only_a_decode_finds_fails_the_frame(api):
    """Ingest checks a colour PNG's chunks and CRCs, not its pixels (service/images.py::
    check_color). A PNG whose CRCs hold but whose image data is not a deflate stream is
    accepted; the worker's decode fails it at once, without retries, saying why."""
    from service.images import check_color, decode_color
    from tests.helpers.app import process_all

    for good in (GOOD_COLOR, _palette_color()):  # what ingest checks, the worker decodes
        assert check_color(good)[0] == decode_color(good)[0].shape[:2]
    parts = f.multipart(_meta(), _damaged_idat(fix_crc=True), GOOD_DEPTH)
    response = api.http.post("/v1/frames", headers=api.headers("robot"), **parts)
    assert response.status_code == 202, response.text
    accepted = response.json()
    process_all(api)
    frame = api.http.get(f"/v1/frames/{accepted['frame_id']}", headers=api.headers("operator"))
    assert frame.json()["state"] == "failed", frame.json()
    assert "color" in frame.json()["error"], frame.json()
    job = api.ctx.jobs.get(accepted["job_id"])
    assert job.state.value == "dead" and job.attempts == 1, job
