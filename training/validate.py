"""``canonnav validate DATASET``: report every bad sample of a ``canonnav-dataset`` with its path.

Checks the index, each shard's file, meta, footprint and array shapes, and each sample's image and
mask (decode, size), camera (finite K without skew, positive focal lengths, |pitch| < 80, height > 0, distortion),
trajectory (length in range, finite) and goal. Nothing raises; every problem becomes a ``Problem``.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from canonnav.dataset import FORMAT_NAME, READABLE_VERSIONS, Footprint, Shard, camera_from_fields, open_dataset
from canonnav.dataset.format import CAMERA_MODEL_CODES, read_arrays
from canonnav.runtime.camera import MAX_ABS_PITCH_DEG

__all__ = ["Problem", "validate_dataset", "validate_shard", "build_parser", "run", "main"]

MIN_TRAJ_LEN = 2
"""A trajectory needs two points to be resampled."""


@dataclass(frozen=True)
class Problem:
    """One problem: the file, the sample index within it (None for the whole file) and what is wrong."""

    path: Path
    index: int | None
    message: str

    def __str__(self) -> str:
        where = f"{self.path}" if self.index is None else f"{self.path}[{self.index}]"
        return f"{where}: {self.message}"


def _expected_shapes(a: dict[str, np.ndarray]) -> dict[str, tuple[int | None, ...]]:
    s = len(a["traj_len"])
    return {"image_bytes": (None,), "image_offsets": (s + 1,), "mask_bytes": (None,), "mask_offsets": (s + 1,),
            "image_size": (s, 2), "K": (s, 3, 3), "dist": (s, None), "pitch_deg": (s,), "height_m": (s,),
            "traj": (s, None, 2), "traj_len": (s,), "goal": (s, 2), "roll_deg": (s,), "yaw_deg": (s,),
            "camera_xy": (s, 2), "camera_model": (s,)}


def _shape_problems(a: dict[str, np.ndarray]) -> Iterator[str]:
    if a["traj_len"].ndim != 1:
        yield f"traj_len must be (S,), got shape {a['traj_len'].shape}"
        return
    for name, want in _expected_shapes(a).items():
        got = a[name].shape
        if len(got) != len(want) or any(w is not None and g != w for g, w in zip(got, want)):
            yield f"{name} has shape {got}, expected {tuple('*' if w is None else w for w in want)}"
    if a["dist"].ndim == 2 and a["dist"].shape[1] not in (0, 4, 5, 8, 12, 14):
        yield f"dist has {a['dist'].shape[1]} coefficients, expected 0, 4, 5, 8, 12 or 14"
    for name in ("image", "mask"):
        off, n = a[f"{name}_offsets"], len(a[f"{name}_bytes"])
        if len(off) and (off[0] != 0 or off[-1] != n or np.any(np.diff(off) < 0)):
            yield f"{name}_offsets are not a non-decreasing 0..{n} partition of {name}_bytes"


def _decode(a: dict[str, np.ndarray], name: str, i: int, flags: int) -> np.ndarray | None:
    off = a[f"{name}_offsets"]
    buf = a[f"{name}_bytes"][off[i]: off[i + 1]]
    return cv2.imdecode(buf, flags) if len(buf) else None


def _image_problems(a: dict[str, np.ndarray], i: int) -> Iterator[str]:
    width, height = (int(v) for v in a["image_size"][i])
    image = _decode(a, "image", i, cv2.IMREAD_COLOR)  # the flags Shard.sample reads with
    if image is None:
        yield "image does not decode (missing, truncated or not an image)"
    elif image.shape[:2] != (height, width):
        yield f"image is {image.shape[1]}x{image.shape[0]} but image_size says {width}x{height}"
    mask = _decode(a, "mask", i, cv2.IMREAD_GRAYSCALE)
    if mask is None:
        yield "mask does not decode (missing, truncated or not an image)"
    elif mask.shape != (height, width):
        size = f"{image.shape[1]}x{image.shape[0]}" if image is not None else f"{width}x{height}"
        yield f"mask is {mask.shape[1]}x{mask.shape[0]} but the image is {size}"


def _camera_problems(a: dict[str, np.ndarray], i: int) -> Iterator[str]:
    k, pitch, height, dist = a["K"][i], float(a["pitch_deg"][i]), float(a["height_m"][i]), a["dist"][i]
    before = []
    if not np.all(np.isfinite(k)):
        before.append(f"K has non-finite entries: {k.tolist()}")
    elif k[0, 0] <= 0 or k[1, 1] <= 0:
        before.append(f"focal lengths must be > 0, got fx={k[0, 0]!r} fy={k[1, 1]!r}")
    if not np.isfinite(pitch) or abs(pitch) >= MAX_ABS_PITCH_DEG:
        before.append(f"pitch_deg must be finite with |pitch| < {MAX_ABS_PITCH_DEG}, got {pitch!r}")
    if not np.isfinite(height) or height <= 0:
        before.append(f"height_m must be finite and > 0, got {height!r}")
    if not np.all(np.isfinite(dist)):
        before.append(f"dist has non-finite entries: {dist.tolist()}")
    yield from before
    if not before:  # the remaining checks of the runtime's Camera (principal point, mount, lens model, ...)
        try:
            camera_from_fields(k, pitch, height, dist, tuple(int(v) for v in a["image_size"][i]),
                               float(a["roll_deg"][i]), float(a["yaw_deg"][i]), tuple(a["camera_xy"][i]),
                               CAMERA_MODEL_CODES[int(a["camera_model"][i])])
        except ValueError as exc:
            yield f"camera: {exc}"


def _path_problems(a: dict[str, np.ndarray], i: int) -> Iterator[str]:
    n, m = int(a["traj_len"][i]), a["traj"].shape[1]
    if not MIN_TRAJ_LEN <= n <= m:
        yield f"traj_len {n} is out of range [{MIN_TRAJ_LEN}, {m}]"
    elif not np.all(np.isfinite(a["traj"][i, :n])):
        yield f"traj has non-finite values in its first traj_len={n} rows"
    if not np.all(np.isfinite(a["goal"][i])):
        yield f"goal has non-finite values: {a['goal'][i].tolist()}"


def _load(path: Path) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    with np.load(path, allow_pickle=False) as z:
        if "meta" in z.files and json.loads(str(z["meta"])).get("version") not in READABLE_VERSIONS:
            return json.loads(str(z["meta"])), {k: z[k] for k in Shard.ARRAYS if k in z.files}
        return read_arrays(z, path)  # the reader's own checks (missing arrays, version, camera_model codes)


def _header_problems(meta: dict[str, Any]) -> Iterator[str]:
    if meta.get("format") != FORMAT_NAME or meta.get("version") not in READABLE_VERSIONS:
        yield (f"format {meta.get('format')!r} v{meta.get('version')!r}, expected {FORMAT_NAME} "
               f"v{' or v'.join(map(str, READABLE_VERSIONS))}")
    try:
        Footprint.from_json(meta["footprint"])
    except (KeyError, TypeError, ValueError) as exc:
        yield f"footprint invalid: {exc!r}" if isinstance(exc, KeyError) else f"footprint invalid: {exc}"


def validate_shard(path: Path) -> list[Problem]:
    """Every problem of one shard file (whole-file problems have index None)."""
    if not path.is_file():
        return [Problem(path, None, "shard file is missing")]
    try:
        meta, arrays = _load(path)
    except Exception as exc:  # noqa: BLE001 - a damaged npz raises many kinds of errors
        return [Problem(path, None, f"unreadable shard: {exc}")]
    problems = [Problem(path, None, m) for m in (*_header_problems(meta), *_shape_problems(arrays))]
    if problems:
        return problems
    for i in range(len(arrays["traj_len"])):
        for check in (_image_problems, _camera_problems, _path_problems):
            problems += [Problem(path, i, m) for m in check(arrays, i)]
    return problems


def validate_dataset(root: str | Path) -> list[Problem]:
    """Every problem of the dataset at ``root``, shard by shard in index order."""
    root = Path(root)
    try:
        index = open_dataset(root)
    except (FileNotFoundError, ValueError, KeyError, TypeError) as exc:  # JSONDecodeError is a ValueError
        return [Problem(root / "dataset.json", None, f"bad dataset index: {exc!r}" if isinstance(exc, KeyError)
                        else str(exc))]
    return [p for shard in index.shards for p in validate_shard(shard)]


def build_parser(parser: argparse.ArgumentParser | None = None) -> argparse.ArgumentParser:
    p = parser or argparse.ArgumentParser(prog="canonnav validate", description=__doc__, allow_abbrev=False)
    p.add_argument("dataset", type=Path, help="dataset root (holds dataset.json)")
    return p


def run(args: argparse.Namespace) -> int:
    problems = validate_dataset(args.dataset)
    for problem in problems:
        print(problem)
    bad = len({(p.path, p.index) for p in problems if p.index is not None})
    print(f"{len(problems)} problem(s), {bad} bad sample(s)" if problems else "no problems found", file=sys.stderr)
    return 1 if problems else 0


def main(argv: list[str] | None = None) -> int:
    return run(build_parser().parse_args(sys.argv[1:] if argv is None else argv))


if __name__ == "__main__":
    sys.exit(main())
