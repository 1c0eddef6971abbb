"""Camera files: the JSON object that describes a user's camera, read and turned into a :class:`Camera` here only.

    {"fx": 381.4, "fy": 381.4, "cx": 319.5, "cy": 239.5, "pitch_deg": 12, "height_m": 0.6,
     "dist": null, "camera_model": "pinhole", "image_size": [640, 480],
     "roll_deg": 0, "yaw_deg": 0, "x_m": 0, "y_m": 0, "goal": [8, 0.5]}

Required: the intrinsics (``fx``, ``fy``, ``cx``, ``cy`` in pixels, or instead ``hfov_deg``, the horizontal
field of view of a pinhole edge to edge, with square pixels and the principal point at the centre), ``pitch_deg``
and ``height_m``. Optional: every other field of :class:`Camera` (their defaults otherwise) and ``goal``
(metres, robot frame). Other keys (e.g. ``description``) are ignored. The CLI (``--camera``), the accuracy gate
of ``canonnav optimize`` and the load test read their files through :func:`load_camera_file`; the CLI merges
its flags into the dict first and builds the camera with :func:`camera_from_dict`.

Every error is an :class:`InputError` whose ``field`` names the key at fault; a file's errors name the file.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, NamedTuple

from .camera import Camera
from .errors import InputError

__all__ = ["INTRINSICS", "OPTIONAL_KEYS", "REQUIRED_KEYS", "CameraFile", "MissingCameraFields", "camera_from_dict",
           "goal_from_dict", "load_camera_file", "read_camera_file"]

INTRINSICS = ("fx", "fy", "cx", "cy")
REQUIRED_KEYS = (*INTRINSICS, "pitch_deg", "height_m")
"""Keys a camera needs; ``hfov_deg`` may stand for the four intrinsics."""
OPTIONAL_KEYS = ("dist", "camera_model", "image_size", "roll_deg", "yaw_deg", "x_m", "y_m", "hfov_deg", "goal")
MOUNT_KEYS = ("roll_deg", "yaw_deg", "x_m", "y_m")


class CameraFile(NamedTuple):
    """What a camera file holds: the camera, and the goal (metres, robot frame) when it has one."""

    camera: Camera
    goal: tuple[float, float] | None


class MissingCameraFields(InputError):
    """Required camera keys are absent. ``fields`` names every one of them; ``field`` is the first."""

    def __init__(self, fields: Sequence[str], message: str) -> None:
        super().__init__(fields[0], message)
        self.fields = tuple(fields)


def _where(source: str | None) -> str:
    return f"{source}: " if source else ""


def read_camera_file(path: str | Path) -> dict[str, Any]:
    """The JSON object of a camera file, as it is; InputError (field ``camera_file``) naming the file when it
    cannot be read, is not JSON or is not an object."""
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except OSError as exc:
        raise InputError("camera_file", f"{path}: {exc.strerror or exc}") from exc
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise InputError("camera_file", f"{path}: not valid JSON ({exc})") from exc
    if not isinstance(data, dict):
        raise InputError("camera_file", f"{path}: expected a JSON object, got {type(data).__name__}")
    return data


def _missing(data: Mapping[str, Any], source: str | None) -> None:
    """MissingCameraFields naming every absent required key (None counts as absent)."""
    hfov = data.get("hfov_deg") is not None
    missing = [k for k in REQUIRED_KEYS if data.get(k) is None and not (hfov and k in INTRINSICS)]
    if not missing:
        return
    unknown = sorted(set(data) - set(REQUIRED_KEYS) - set(OPTIONAL_KEYS) - {"description"})
    hint = f"; unknown keys {', '.join(unknown)}" if unknown else ""
    intrinsics = [k for k in missing if k in INTRINSICS]
    alt = " (or hfov_deg for the four intrinsics)" if intrinsics == list(INTRINSICS) else ""
    raise MissingCameraFields(missing, f"{_where(source)}missing camera fields {', '.join(missing)}{alt}{hint}")


def _intrinsics(data: Mapping[str, Any], image_size: tuple[int, int] | None, source: str | None) -> dict[str, Any]:
    """fx, fy, cx, cy (and image_size) as given, or from ``hfov_deg`` through ``Camera.from_hfov``."""
    if data.get("hfov_deg") is None:
        return {k: data[k] for k in INTRINSICS} | {"image_size": image_size}
    both = [k for k in INTRINSICS if data.get(k) is not None]
    if both:
        raise InputError("hfov_deg", f"{_where(source)}hfov_deg and {', '.join(both)} both given: the intrinsics "
                                     "come either from hfov_deg or from fx, fy, cx, cy")
    if data.get("camera_model", "pinhole") == "fisheye":
        raise InputError("hfov_deg", f"{_where(source)}hfov_deg describes a pinhole; a fisheye camera needs fx, fy, "
                                     "cx, cy")
    if image_size is None:
        raise InputError("hfov_deg", f"{_where(source)}hfov_deg needs the image size (image_size, or the image)")
    pinhole = Camera.from_hfov(image_size[0], image_size[1], data["hfov_deg"], data["pitch_deg"], data["height_m"])
    return {k: getattr(pinhole, k) for k in (*INTRINSICS, "image_size")}


def _image_size(data: Mapping[str, Any], frame_size: tuple[int, int] | None) -> tuple[int, int] | None:
    size = data.get("image_size")
    if size is None:
        return frame_size if data.get("hfov_deg") is not None else None
    if isinstance(size, str | bytes) or not isinstance(size, Sequence):
        raise InputError("image_size", f"image_size must be [width, height] in pixels, got {size!r}")
    return tuple(size)  # type: ignore[return-value]  # Camera checks the two ints


def camera_from_dict(data: Mapping[str, Any], frame_size: tuple[int, int] | None = None,
                     source: str | None = None) -> Camera:
    """A Camera from every field of a camera dict (keys as in the module docstring; None = absent).

    ``frame_size`` (width, height) of the image the camera took is the size ``hfov_deg`` spans when the dict has
    no ``image_size``. ``source`` (e.g. the file name) prefixes every message. Raises MissingCameraFields naming
    every absent required key, else InputError naming the key of the first bad value.
    """
    _missing(data, source)
    mount = {k: data[k] for k in MOUNT_KEYS if data.get(k) is not None}
    model = data.get("camera_model")
    lens = {"dist": data.get("dist"), "camera_model": "pinhole" if model is None else model}
    try:
        intrinsics = _intrinsics(data, _image_size(data, frame_size), source)
        return Camera(pitch_deg=data["pitch_deg"], height_m=data["height_m"], **intrinsics, **lens, **mount)
    except InputError as exc:
        if data.get("hfov_deg") is not None and exc.field in INTRINSICS:  # computed, not given: hfov is at fault
            raise InputError("hfov_deg", f"{_where(source)}{exc} (from hfov_deg {data['hfov_deg']!r})") from None
        field = "image_size" if exc.field in ("width", "height") else exc.field  # Camera.from_hfov's names
        if field != exc.field or (source and not str(exc).startswith(_where(source))):
            raise InputError(field, f"{_where(source)}{exc}") from None
        raise


def goal_from_dict(data: Mapping[str, Any], source: str | None = None) -> tuple[float, float] | None:
    """The dict's ``goal`` [x, y] (metres, robot frame) as two floats, None when absent; InputError ``goal``."""
    value = data.get("goal")
    if value is None:
        return None
    try:
        x, y = (float(v) for v in value)
    except (TypeError, ValueError):
        raise InputError("goal", f"{_where(source)}goal must be [x, y] in metres, got {value!r}") from None
    return x, y


def load_camera_file(path: str | Path, frame_size: tuple[int, int] | None = None) -> CameraFile:
    """Read a camera file and build its camera and goal; every error names the file (and the key)."""
    data = read_camera_file(path)
    return CameraFile(camera_from_dict(data, frame_size, source=str(path)), goal_from_dict(data, source=str(path)))

