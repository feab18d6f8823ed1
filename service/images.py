"""Strict decoding of the frame contract's images (colour PNG/JPEG 8-bit RGB, depth PNG16)."""

from __future__ import annotations

import struct

import cv2
import numpy as np

from service.errors import ValidationFailed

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


def _check_size(data: bytes, fmt: str, field: str, max_pixels: int) -> None:
    try:
        width, height = image_size(data, fmt)
    except ValueError as exc:
        raise ValidationFailed(f"{field} {fmt.upper()} has no valid header", field=field) from exc
    if not (0 < width <= MAX_SIDE_PX and 0 < height <= MAX_SIDE_PX):
        raise ValidationFailed(
            f"{field} is {width}x{height}; at most {MAX_SIDE_PX} px per side", field=field
        )
    if width * height > max_pixels:
        raise ValidationFailed(
            f"{field} is {width}x{height}, {width * height} pixels; at most {max_pixels} "
            "(OBJECTWORLD_MAX_IMAGE_PIXELS)",
            field=field,
        )


def _check_complete(data: bytes, fmt: str, field: str) -> None:
    if fmt == "png":
        if not data.endswith(PNG_IEND):
            raise ValidationFailed(
                f"{field} PNG is truncated (no IEND chunk at the end)", field=field
            )
    elif not data.rstrip(b"\x00").endswith(JPEG_EOI):
        raise ValidationFailed(f"{field} JPEG is truncated (no EOI marker)", field=field)


def _decode(data: bytes, field: str, max_pixels: int) -> tuple[np.ndarray, str]:
    if not data:
        raise ValidationFailed(f"{field} is empty", field=field)
    fmt = sniff_format(data)
    if fmt is None:
        raise ValidationFailed(f"{field} must be a PNG or JPEG image", field=field)
    _check_complete(data, fmt, field)
    _check_size(data, fmt, field, max_pixels)
    image = cv2.imdecode(np.frombuffer(data, dtype=np.uint8), cv2.IMREAD_UNCHANGED)
    if image is None:
        raise ValidationFailed(f"{field} could not be decoded as {fmt.upper()}", field=field)
    return image, fmt


def decode_color(
    data: bytes, *, field: str = "color", max_pixels: int = MAX_IMAGE_PIXELS
) -> tuple[np.ndarray, str]:
    """8-bit RGB image (H, W, 3) and its format; raises ValidationFailed naming ``field``."""
    image, fmt = _decode(data, field, max_pixels)
    if image.dtype != np.uint8:
        raise ValidationFailed(f"{field} must be 8-bit, got {image.dtype}", field=field)
    channels = 1 if image.ndim == 2 else image.shape[2]
    if channels != 3:
        raise ValidationFailed(f"{field} must be RGB (3 channels), got {channels}", field=field)
    return cv2.cvtColor(image, cv2.COLOR_BGR2RGB), fmt


def decode_depth(
    data: bytes, *, field: str = "depth", max_pixels: int = MAX_IMAGE_PIXELS
) -> np.ndarray:
    """16-bit single-channel depth image (H, W) in sensor units; raises ValidationFailed."""
    if sniff_format(data) == "jpeg":  # refused before it is decoded
        raise ValidationFailed(f"{field} must be a 16-bit PNG, got JPEG", field=field)
    image, _ = _decode(data, field, max_pixels)
    if image.dtype != np.uint16:
        bits = image.dtype.itemsize * 8
        raise ValidationFailed(f"{field} must be a 16-bit PNG, got {bits}-bit", field=field)
    if image.ndim != 2:
        raise ValidationFailed(f"{field} must have one channel, got {image.shape[2]}", field=field)
    return image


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
