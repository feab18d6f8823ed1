"""Strict decoding of the frame contract's images (colour PNG/JPEG 8-bit RGB, depth PNG16):
complete, within the size limits read from the header before anything is decoded, of the
right depth and channels; each failure a ValidationFailed naming the part."""

from __future__ import annotations

import cv2
import numpy as np

from models.images import (
    JPEG_EOI,
    MAX_IMAGE_PIXELS,
    MAX_SIDE_PX,
    PNG_IEND,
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
