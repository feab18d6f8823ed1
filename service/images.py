"""Strict decoding of the frame contract's images (colour PNG/JPEG 8-bit RGB, depth PNG16):
complete, within the size limits read from the header before anything is decoded, of the
right depth and channels; each failure a ValidationFailed naming the part."""

from __future__ import annotations

import struct
import zlib

import cv2
import numpy as np

from models.images import (
    JPEG_EOI,
    MAX_IMAGE_PIXELS,
    MAX_SIDE_PX,
    PNG_IEND,
    PNG_SIGNATURE,
    image_size,
    sniff_format,
)
from service.errors import ValidationFailed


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


#: PNG colour types (IHDR, PNG specification Sec. 11.2.2) and the channels OpenCV decodes
#: them to: grey, truecolour, palette (expanded to RGB), grey + alpha, truecolour + alpha
_PNG_CHANNELS = {0: 1, 2: 3, 3: 3, 4: 2, 6: 4}


def check_color(
    data: bytes, *, field: str = "color", max_pixels: int = MAX_IMAGE_PIXELS
) -> tuple[tuple[int, int], str]:
    """What ``decode_color`` checks, without decoding a PNG's pixels: ((height, width), format).

    A PNG is read chunk by chunk (PNG specification Sec. 5.3): every chunk whole and its
    CRC-32 right, IHDR first, image data present, IEND last; the colour type and bit depth
    from IHDR (and no tRNS chunk, which decodes as alpha) must give 8-bit RGB. The CRCs
    find a file damaged on its way (a changed or missing byte) at a tenth of a
    decode's cost (0.5 against 5.2 ms for a 640 x 480 frame), so that ingest does not
    decode a colour image only to throw it away; the worker decodes it. A JPEG has no
    checksums and is decoded."""
    if sniff_format(data) != "png":
        image, fmt = decode_color(data, field=field, max_pixels=max_pixels)
        return image.shape[:2], fmt
    _check_complete(data, "png", field)
    _check_size(data, "png", field, max_pixels)
    view = memoryview(data)  # chunks checked in place, not copied
    pos, first, idat, transparent, palette = len(PNG_SIGNATURE), True, False, False, False
    bits = color_type = -1
    width = height = 0
    while pos < len(data):
        if pos + 12 > len(data):
            raise ValidationFailed(f"{field} PNG ends inside a chunk", field=field)
        length, kind = struct.unpack(">I4s", data[pos : pos + 8])
        end = pos + 12 + length
        if end > len(data):
            raise ValidationFailed(f"{field} PNG chunk {kind!r} runs past the end", field=field)
        (crc,) = struct.unpack(">I", data[end - 4 : end])
        if zlib.crc32(view[pos + 4 : end - 4]) != crc:
            raise ValidationFailed(f"{field} PNG is damaged (chunk {kind!r} fails its CRC)",
                                   field=field)  # fmt: skip
        if first:
            if kind != b"IHDR" or length != 13:
                raise ValidationFailed(f"{field} PNG does not begin with IHDR", field=field)
            width, height, bits, color_type = struct.unpack(">IIBB", data[pos + 8 : pos + 18])
        idat |= kind == b"IDAT"
        transparent |= kind == b"tRNS"  # OpenCV decodes it as an alpha channel
        palette |= kind == b"PLTE"
        first = False
        pos = end
        if kind == b"IEND":
            break
    if pos != len(data):
        raise ValidationFailed(f"{field} PNG has data after its IEND chunk", field=field)
    if not idat:
        raise ValidationFailed(f"{field} PNG has no image data (IDAT)", field=field)
    if color_type == 3 and not palette:
        raise ValidationFailed(f"{field} PNG is a palette image without a palette (PLTE)",
                               field=field)  # fmt: skip
    channels = _PNG_CHANNELS.get(color_type)
    if channels is not None and transparent:
        channels += 1
    if channels is None:
        raise ValidationFailed(f"{field} PNG has an unknown colour type {color_type}",
                               field=field)  # fmt: skip
    if channels != 3:
        raise ValidationFailed(f"{field} must be RGB (3 channels), got {channels}", field=field)
    if color_type == 2 and bits != 8:
        raise ValidationFailed(f"{field} must be 8-bit, got {bits}-bit", field=field)
    return (height, width), "png"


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
