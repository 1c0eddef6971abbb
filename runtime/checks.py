"""Input checks shared by the runtime's stages; each failure is an :class:`InputError` naming the field."""

from __future__ import annotations

import math
from numbers import Integral, Real

import numpy as np

from .errors import InputError

__all__ = ["check_image", "finite_array", "finite_float", "positive_int"]


def finite_float(field: str, value: object) -> float:
    """A finite real scalar as float; bools, non-numbers, NaN and inf are refused."""
    if isinstance(value, bool) or not isinstance(value, Real | np.floating | np.integer):
        raise InputError(field, f"{field} must be a real number, got {value!r}")
    out = float(value)
    if not math.isfinite(out):
        raise InputError(field, f"{field} must be finite, got {value!r}")
    return out


def positive_int(field: str, value: object) -> int:
    """An integer (Python or numpy, not bool) that must be > 0."""
    if isinstance(value, bool) or not isinstance(value, Integral | np.integer) or int(value) <= 0:
        raise InputError(field, f"{field} must be a positive int, got {value!r}")
    return int(value)


def finite_array(field: str, value: object, shape: tuple[int, ...]) -> np.ndarray:
    """A float64 array of exactly ``shape`` with only finite entries."""
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InputError(field, f"{field} must be numeric, got {value!r}") from exc
    if arr.shape != shape:
        raise InputError(field, f"{field} must have shape {shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InputError(field, f"{field} must be finite, got {arr.tolist()!r}")
    return arr


def check_image(image: object) -> np.ndarray:
    """Accept only a non-empty (H, W, 3) uint8 numpy array (8-bit colour, any channel order)."""
    if not isinstance(image, np.ndarray):
        raise InputError("image", f"image must be a numpy array, got {type(image).__name__}")
    if image.size == 0:
        raise InputError("image", f"image must be non-empty, got shape {image.shape}")
    if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
        raise InputError("image", f"image must be (H, W, 3) uint8, got shape {image.shape} dtype {image.dtype}")
    return image
