"""Upload decoding: PNG or JPEG only, dimensions read from the header and checked BEFORE any decode.

A decompression bomb (a few kB of PNG claiming 100000 x 100000 pixels) is refused from its IHDR
chunk / JPEG SOF segment alone; OpenCV only ever sees images within ``max_pixels``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from fastapi import UploadFile

from canonnav.runtime import InputError
from canonnav.runtime.imagefile import decode_frame

from .errors import ApiError

__all__ = ["ImageHeader", "check_pixels", "check_upload_type", "decode_image", "read_header", "read_upload"]

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
JPEG_SOI = b"\xff\xd8"
# SOF0..SOF15 carry the frame size; C4 (DHT), C8 (JPG) and CC (DAC) share the range but are not frames.
JPEG_SOF = frozenset(range(0xC0, 0xD0)) - {0xC4, 0xC8, 0xCC}
JPEG_STANDALONE = frozenset({0x01, 0xD8, *range(0xD0, 0xD8)})
ACCEPTED_PART_TYPES = frozenset({"image/png", "image/jpeg", "image/jpg", "image/pjpeg",
                                 "application/octet-stream", ""})


@dataclass(frozen=True)
class ImageHeader:
    """Format and size of an uploaded image, from its first bytes."""

    format: str  # "png" or "jpeg"
    width: int
    height: int


def _undecodable(field: str, why: str) -> ApiError:
    return ApiError(400, "undecodable_image", f"{field}: {why}", field)


def _png_size(data: bytes, field: str) -> tuple[int, int]:
    # signature (8) | chunk length (4) | b"IHDR" | width (4) | height (4) | ...
    if len(data) < 24 or data[12:16] != b"IHDR":
        raise _undecodable(field, "PNG without a complete IHDR chunk")
    return int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")


def _jpeg_size(data: bytes, field: str) -> tuple[int, int]:
    """Walk the JPEG marker segments up to the first SOFn: (width, height)."""
    i, n = 2, len(data)
    while i < n:
        if data[i] != 0xFF:
            raise _undecodable(field, f"JPEG marker expected at byte {i}")
        while i < n and data[i] == 0xFF:  # fill bytes
            i += 1
        if i >= n:
            break
        marker = data[i]
        i += 1
        if marker in JPEG_STANDALONE:
            continue
        if marker in (0xD9, 0xDA):  # EOI or start of scan before any frame header
            break
        if i + 2 > n:
            break
        length = int.from_bytes(data[i:i + 2], "big")
        if length < 2:
            raise _undecodable(field, f"JPEG segment of length {length} at byte {i}")
        if marker in JPEG_SOF:
            if i + 7 > n:
                break
            # length (2) | precision (1) | height (2) | width (2) | components (1)
            return int.from_bytes(data[i + 5:i + 7], "big"), int.from_bytes(data[i + 3:i + 5], "big")
        i += length
    raise _undecodable(field, "JPEG without a frame header (SOF) before its image data")


def read_header(data: bytes, field: str = "image") -> ImageHeader:
    """Format and dimensions from the magic bytes and the PNG IHDR / JPEG SOF; 415 for other formats."""
    if not data:
        raise ApiError(422, "missing_field", f"{field}: the uploaded file is empty", field)
    if data.startswith(PNG_SIGNATURE):
        fmt, (width, height) = "png", _png_size(data, field)
    elif data.startswith(JPEG_SOI):
        fmt, (width, height) = "jpeg", _jpeg_size(data, field)
    else:
        raise ApiError(415, "unsupported_media_type",
                       f"{field}: not a PNG or JPEG file (starts with {data[:8]!r})", field)
    if width <= 0 or height <= 0:
        raise _undecodable(field, f"{fmt.upper()} header gives a size of {width}x{height}")
    return ImageHeader(fmt, width, height)


def check_pixels(header: ImageHeader, max_pixels: int, field: str = "image") -> None:
    """413 when the header's width x height exceeds ``max_pixels`` (nothing has been decoded yet)."""
    pixels = header.width * header.height
    if pixels > max_pixels:
        raise ApiError(413, "image_too_large", f"{field}: {header.width}x{header.height} = {pixels} pixels, "
                       f"over the limit of {max_pixels} (CANONNAV_MAX_PIXELS)", field)


def decode_image(data: bytes, header: ImageHeader, max_pixels: int, field: str = "image",
                 to_rgb: bool = True) -> np.ndarray:
    """Decode to (H, W, 3) uint8 after the pixel check; ``to_rgb``: OpenCV's BGR order swapped to RGB."""
    check_pixels(header, max_pixels, field)
    try:
        image = decode_frame(data, field, to_rgb=to_rgb)  # the CLI's decoder (EXIF orientation ignored)
    except InputError:
        raise _undecodable(field, f"OpenCV cannot decode this {header.format.upper()} file completely "
                                  "(truncated or corrupt)") from None
    if image.shape[:2] != (header.height, header.width):
        raise _undecodable(field, f"decoded size {image.shape[1]}x{image.shape[0]} differs from the header's "
                           f"{header.width}x{header.height}")
    return image


def check_upload_type(upload: UploadFile, field: str) -> None:
    """415 when the part declares a content type that is not an image we read (octet-stream is fine)."""
    declared = (upload.content_type or "").split(";", 1)[0].strip().lower()
    if declared not in ACCEPTED_PART_TYPES:
        raise ApiError(415, "unsupported_media_type",
                       f"{field}: content type {declared!r}; send image/png or image/jpeg", field)


async def read_upload(upload: UploadFile, field: str, max_bytes: int) -> bytes:
    """The part's bytes, reading at most ``max_bytes + 1`` of them (413 beyond ``max_bytes``)."""
    data = await upload.read(max_bytes + 1)
    if len(data) > max_bytes:
        raise ApiError(413, "payload_too_large", f"{field}: over {max_bytes} bytes (CANONNAV_MAX_UPLOAD_BYTES)",
                       field)
    return data
