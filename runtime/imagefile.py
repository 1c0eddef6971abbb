"""Camera frames from encoded bytes, exactly as the sensor produced them: one decoder for the CLI and the
service, so both accept and refuse the same files.

- EXIF orientation is ignored (``cv2.IMREAD_IGNORE_ORIENTATION``): a robot's camera frame is used in the
  sensor's pixel layout, which the intrinsics describe; rotating it by a tag would plan in a wrong frame.
- The decode is OpenCV's in-memory one (``cv2.imdecode``), which refuses a truncated JPEG or PNG, where
  ``cv2.imread`` would return the file with its missing rows filled grey.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from .errors import InputError

__all__ = ["DECODE_FLAGS", "decode_frame", "read_frame"]

DECODE_FLAGS = cv2.IMREAD_COLOR | cv2.IMREAD_IGNORE_ORIENTATION
"""Three channels, 8 bits, the sensor's pixel layout whatever the EXIF orientation tag says."""


def decode_frame(data: bytes, field: str = "image", to_rgb: bool = True) -> np.ndarray:
    """Encoded PNG / JPEG bytes -> (H, W, 3) uint8, RGB (``to_rgb``) or OpenCV's BGR.

    Raises InputError(field) when OpenCV cannot decode all of it (not an image, truncated, corrupt)."""
    if not data:
        raise InputError(field, f"{field}: the file is empty")
    bgr = cv2.imdecode(np.frombuffer(data, np.uint8), DECODE_FLAGS)
    if bgr is None or bgr.ndim != 3 or bgr.shape[2] != 3:
        raise InputError(field, f"{field}: OpenCV cannot decode it as a complete PNG or JPEG image "
                                "(not an image, truncated or corrupt)")
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB) if to_rgb else bgr


def read_frame(path: str | Path, field: str = "image") -> np.ndarray:
    """An image file -> (H, W, 3) uint8 RGB via ``decode_frame``; InputError(field) naming the path."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise InputError(field, f"{path}: {exc.strerror or exc}") from None
    try:
        return decode_frame(data, field)
    except InputError as exc:
        raise InputError(field, str(exc).replace(f"{field}:", f"{path}:", 1)) from None
