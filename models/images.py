"""The frame contract's image formats (colour PNG/JPEG 8-bit RGB, depth PNG16): header facts
read without decoding, and the encoders a robot (the simulator) posts with. The strict
decoding the API applies is ``service.images``."""

from __future__ import annotations

import struct

import cv2
import numpy as np

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
PNG_IEND = b"\x00\x00\x00\x00IEND\xaeB`\x82"
JPEG_SOI = b"\xff\xd8\xff"
JPEG_EOI = b"\xff\xd9"
#: Refuse to decode images larger than this on either side (decompression bombs).
MAX_SIDE_PX = 8192
#: ... or with more pixels than this (``OBJECTWORLD_MAX_IMAGE_PIXELS``): the largest common
#: RGB-D sensor's colour image, 4096 x 3072. Both are read from the header, before decoding.
MAX_IMAGE_PIXELS = 4096 * 3072
#: JPEG start-of-frame markers (baseline, progressive, lossless ...; not DHT, JPG, DAC)
_JPEG_SOF = set(range(0xC0, 0xD0)) - {0xC4, 0xC8, 0xCC}


def sniff_format(data: bytes) -> str | None:
    if data.startswith(PNG_SIGNATURE):
        return "png"
    if data.startswith(JPEG_SOI):
        return "jpeg"
    return None


def png_size(data: bytes) -> tuple[int, int]:
    """(width, height) from the IHDR chunk, without decoding."""
    if len(data) < 24 or data[12:16] != b"IHDR":
        raise ValueError("no IHDR chunk")
    width, height = struct.unpack(">II", data[16:24])
    return int(width), int(height)


def jpeg_size(data: bytes) -> tuple[int, int]:
    """(width, height) from the first start-of-frame segment, without decoding."""
    i = 2
    while i + 4 <= len(data):
        if data[i] != 0xFF:
            raise ValueError("not a JPEG marker")
        marker = data[i + 1]
        if marker == 0xFF:  # fill byte
            i += 1
            continue
        if marker == 0x01 or 0xD0 <= marker <= 0xD8:  # markers without a length
            i += 2
            continue
        (length,) = struct.unpack(">H", data[i + 2 : i + 4])
        if marker in _JPEG_SOF:
            if i + 9 > len(data):
                break
            height, width = struct.unpack(">HH", data[i + 5 : i + 9])
            return int(width), int(height)
        if marker in (0xD9, 0xDA):  # end of image, or scan data before any frame header
            break
        i += 2 + length
    raise ValueError("no start-of-frame segment")


def image_size(data: bytes, fmt: str) -> tuple[int, int]:
    """(width, height) of a PNG or JPEG from its header; ValueError if it has none."""
    return png_size(data) if fmt == "png" else jpeg_size(data)


def encode_color_png(rgb: np.ndarray) -> bytes:
    """(H, W, 3) uint8 RGB -> PNG bytes."""
    ok, buf = cv2.imencode(".png", cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2BGR))
    if not ok:
        raise ValueError("could not encode colour PNG")
    return buf.tobytes()


def encode_depth_png(depth: np.ndarray) -> bytes:
    """(H, W) uint16 depth in sensor units -> 16-bit PNG bytes."""
    if depth.dtype != np.uint16 or depth.ndim != 2:
        raise ValueError("depth must be a (H, W) uint16 array")
    ok, buf = cv2.imencode(".png", depth)
    if not ok:
        raise ValueError("could not encode depth PNG")
    return buf.tobytes()


def read_depth_png(data: bytes) -> np.ndarray:
    """A 16-bit one-channel PNG -> (H, W) uint16; ValueError otherwise (a recorded
    sequence's depth, before it is re-projected)."""
    image = cv2.imdecode(np.frombuffer(data, dtype=np.uint8), cv2.IMREAD_UNCHANGED)
    if image is None or image.dtype != np.uint16 or image.ndim != 2:
        raise ValueError("depth is not a 16-bit one-channel PNG")
    return image
