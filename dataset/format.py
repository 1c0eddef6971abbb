"""On-disk dataset format ``canonnav-dataset`` v2: image-goal-trajectory samples from many platforms.

Layout::

    DATASET/
      dataset.json            {"format": "canonnav-dataset", "version": 2, "shards": [...], "description": ...}
      shards/NAME.npz         one episode or chunk per file (numpy .npz, no pickles)
      labels/NAME.npz         pseudo-labels written by ``canonnav labels`` (see canonnav.training.labels)

A shard holds S samples recorded by one platform (one robot footprint). Arrays in ``shards/NAME.npz``:

    meta           () str       JSON: format, version, platform, episode, footprint {kind: disc, radius_m} |
                                {kind: polygon, points: [[x, y], ...]} (robot frame, metres)
    image_bytes    (T,) uint8   PNG-encoded RGB images, concatenated; image i is
    image_offsets  (S+1,) int64 image_bytes[image_offsets[i]:image_offsets[i+1]]
    mask_bytes     (T',) uint8  PNG-encoded traversability masks (255 traversable, 0 not), same image size
    mask_offsets   (S+1,) int64
    image_size     (S, 2) int32 (width, height) of image and mask
    K              (S, 3, 3)    pinhole intrinsics (pixels)
    dist           (S, D)       distortion coefficients of camera_model (D = 0 when undistorted; a fisheye's
                                k1..k4 in its first 4 entries)
    pitch_deg      (S,)         camera pitch, positive = down
    height_m       (S,)         camera height above the ground
    roll_deg       (S,)         v2: camera mount roll, REP-103, right side down positive (``Camera.roll_deg``)
    yaw_deg        (S,)         v2: camera mount yaw, left positive
    camera_xy      (S, 2)       v2: camera position in the robot's base frame, metres
    camera_model   (S,) uint8   v2: 0 pinhole (OpenCV's standard model), 1 fisheye (cv2.fisheye)
    traj           (S, M, 2)    expert trajectory in the robot's base frame at the sample time (x fwd, y left,
                                metres), dense enough to resample; NaN rows after traj_len[i]
    traj_len       (S,) int32
    goal           (S, 2)       goal in the robot's base frame, metres

Version 1 shards (no v2 arrays) still read: a level, forward pinhole at the base frame's origin. Training and
the labels work in the camera's ground frame (``Sample.to_camera_ground``), as the planner does.

Numbers only: numpy, OpenCV and ``canonnav.runtime`` (for the ``Camera`` of a sample), no torch, so datasets
can be written (``canonnav sim generate``) and checked (``canonnav validate``) on any machine.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from canonnav.runtime import Camera
from canonnav.runtime.geometry import to_camera_ground

__all__ = ["FORMAT_NAME", "FORMAT_VERSION", "READABLE_VERSIONS", "Footprint", "Sample", "Shard", "write_shard",
           "write_index", "open_dataset", "DatasetIndex", "camera_from_fields", "camera_from_sample", "read_arrays"]

FORMAT_NAME = "canonnav-dataset"
FORMAT_VERSION = 2
READABLE_VERSIONS = (1, 2)
CAMERA_MODEL_CODES = ("pinhole", "fisheye")
"""camera_model array codes: index = code."""


@dataclass(frozen=True)
class Footprint:
    """Robot footprint in the robot frame: a disc of ``radius_m`` or a polygon (P, 2)."""

    kind: str
    radius_m: float | None = None
    points: tuple[tuple[float, float], ...] | None = None

    def __post_init__(self) -> None:
        if self.kind == "disc":
            if self.radius_m is None or not np.isfinite(self.radius_m) or self.radius_m <= 0:
                raise ValueError(f"footprint radius_m must be a positive number, got {self.radius_m!r}")
        elif self.kind == "polygon":
            pts = np.asarray(self.points, dtype=np.float64)
            if pts.ndim != 2 or pts.shape[1] != 2 or len(pts) < 3 or not np.all(np.isfinite(pts)):
                raise ValueError(f"footprint points must be (P>=3, 2) finite, got {self.points!r}")
        else:
            raise ValueError(f"footprint kind must be 'disc' or 'polygon', got {self.kind!r}")

    def to_json(self) -> dict[str, Any]:
        if self.kind == "disc":
            return {"kind": "disc", "radius_m": self.radius_m}
        return {"kind": "polygon", "points": [list(p) for p in self.points or ()]}

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> Footprint:
        if d.get("kind") == "polygon":
            return cls("polygon", points=tuple(tuple(map(float, p)) for p in d["points"]))
        return cls(d.get("kind", "?"), radius_m=d.get("radius_m"))

    def cell_mask(self, resolution_m: float) -> tuple[np.ndarray, np.ndarray]:
        """Offsets (K, 2) in metres of the grid cells (centres) the footprint covers, robot at the origin,
        x forward, y left; and their (row, col) offsets (K, 2) in cells."""
        extent = self.radius_m if self.kind == "disc" else float(np.abs(np.asarray(self.points)).max())
        n = int(np.ceil(extent / resolution_m))
        idx = np.arange(-n, n + 1)
        di, dj = np.meshgrid(idx, idx, indexing="ij")
        xy = np.stack([di.ravel(), dj.ravel()], -1) * resolution_m
        if self.kind == "disc":
            inside = np.hypot(xy[:, 0], xy[:, 1]) <= self.radius_m + 1e-9  # cells on the rim count
        else:
            poly = np.asarray(self.points, np.float32)
            inside = np.array([cv2.pointPolygonTest(poly, (float(x), float(y)), False) >= 0 for x, y in xy])
        return xy[inside], np.stack([di.ravel(), dj.ravel()], -1)[inside]


@dataclass
class Sample:
    """One training sample (arrays as described in the module docstring)."""

    image: np.ndarray  # (H, W, 3) uint8 RGB
    mask: np.ndarray  # (H, W) bool, True = traversable
    K: np.ndarray  # (3, 3)
    pitch_deg: float
    height_m: float
    trajectory: np.ndarray  # (M, 2) metres, robot frame
    goal: np.ndarray  # (2,)
    dist: np.ndarray = field(default_factory=lambda: np.zeros(0))  # (D,)
    roll_deg: float = 0.0
    yaw_deg: float = 0.0
    camera_xy: tuple[float, float] = (0.0, 0.0)
    camera_model: str = "pinhole"

    def to_camera_ground(self, points: np.ndarray) -> np.ndarray:
        """Base-frame points (..., 2) of this sample (its goal, waypoints resampled from its trajectory, which
        starts at the robot) -> the camera's ground frame (``geometry.to_camera_ground``), where the labels and
        the training targets live: the planner's own boundary, so training matches inference."""
        return to_camera_ground(points, self.camera_xy)


def camera_from_fields(K: np.ndarray, pitch_deg: float, height_m: float, dist: np.ndarray,
                       image_size: tuple[int, int], roll_deg: float = 0.0, yaw_deg: float = 0.0,
                       camera_xy: tuple[float, float] = (0.0, 0.0), camera_model: str = "pinhole") -> Camera:
    """A sample's ``Camera`` from its stored fields: distortion none when D = 0 (or all zeros for a pinhole), a
    fisheye's first 4 entries. A skewed K is refused (``Camera.from_matrix``), never silently dropped."""
    d = np.asarray(dist, np.float64).ravel()
    if camera_model == "fisheye":
        coeffs: tuple[float, ...] | None = tuple(np.r_[d, np.zeros(4)][:4]) if not np.any(d[4:]) else tuple(d)
    else:
        coeffs = tuple(d) if np.any(d) else None
    return Camera.from_matrix(K, pitch_deg, height_m, dist=coeffs, image_size=image_size, roll_deg=roll_deg,
                              yaw_deg=yaw_deg, x_m=float(camera_xy[0]), y_m=float(camera_xy[1]),
                              camera_model=camera_model)


def camera_from_sample(sample: Sample) -> Camera:
    """The sample's source camera: K, pitch, height, mount, lens model and distortion, image_size from the image.

    The one place a dataset sample becomes a ``canonnav.runtime.Camera`` (training inputs, labels, the
    labels picture, evaluation).
    """
    return camera_from_fields(sample.K, sample.pitch_deg, sample.height_m, sample.dist,
                              (sample.image.shape[1], sample.image.shape[0]), sample.roll_deg, sample.yaw_deg,
                              sample.camera_xy, sample.camera_model)


def _encode(images: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    chunks = []
    for img in images:
        ok, buf = cv2.imencode(".png", img)
        if not ok:
            raise ValueError("could not PNG-encode an image")
        chunks.append(buf.ravel())
    offsets = np.cumsum([0] + [len(c) for c in chunks]).astype(np.int64)
    return (np.concatenate(chunks) if chunks else np.zeros(0, np.uint8)), offsets


def write_shard(path: str | Path, samples: list[Sample], footprint: Footprint, **meta: Any) -> Path:
    """Write ``samples`` (one platform) to ``path`` (.npz). ``meta`` keys (platform, episode, ...) go to meta."""
    if not samples:
        raise ValueError("a shard needs at least one sample")
    bad = sorted({s.camera_model for s in samples} - set(CAMERA_MODEL_CODES))
    if bad:
        raise ValueError(f"camera_model must be one of {', '.join(CAMERA_MODEL_CODES)}, got {bad}")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    m = max(len(s.trajectory) for s in samples)
    d = max(len(s.dist) for s in samples)
    traj = np.full((len(samples), m, 2), np.nan, np.float32)
    dist = np.zeros((len(samples), d))
    for i, s in enumerate(samples):
        traj[i, : len(s.trajectory)] = s.trajectory
        dist[i, : len(s.dist)] = s.dist
    image_bytes, image_offsets = _encode([cv2.cvtColor(s.image, cv2.COLOR_RGB2BGR) for s in samples])
    mask_bytes, mask_offsets = _encode([np.where(s.mask, 255, 0).astype(np.uint8) for s in samples])
    header = {"format": FORMAT_NAME, "version": FORMAT_VERSION, "footprint": footprint.to_json(), **meta}
    np.savez(
        path, meta=np.array(json.dumps(header)), image_bytes=image_bytes, image_offsets=image_offsets,
        mask_bytes=mask_bytes, mask_offsets=mask_offsets,
        image_size=np.array([[s.image.shape[1], s.image.shape[0]] for s in samples], np.int32),
        K=np.stack([np.asarray(s.K, np.float64) for s in samples]), dist=dist,
        pitch_deg=np.array([s.pitch_deg for s in samples], np.float64),
        height_m=np.array([s.height_m for s in samples], np.float64),
        traj=traj, traj_len=np.array([len(s.trajectory) for s in samples], np.int32),
        goal=np.stack([np.asarray(s.goal, np.float32) for s in samples]),
        roll_deg=np.array([s.roll_deg for s in samples], np.float64),
        yaw_deg=np.array([s.yaw_deg for s in samples], np.float64),
        camera_xy=np.array([s.camera_xy for s in samples], np.float64).reshape(len(samples), 2),
        camera_model=np.array([CAMERA_MODEL_CODES.index(s.camera_model) for s in samples], np.uint8),
    )
    return path


class Shard:
    """Read access to one shard; images are decoded on demand."""

    ARRAYS = ("image_bytes", "image_offsets", "mask_bytes", "mask_offsets", "image_size", "K", "dist",
              "pitch_deg", "height_m", "traj", "traj_len", "goal")
    V2_ARRAYS = ("roll_deg", "yaw_deg", "camera_xy", "camera_model")

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        with np.load(self.path, allow_pickle=False) as z:
            self.meta, self.arrays = read_arrays(z, self.path)
        self.footprint = Footprint.from_json(self.meta["footprint"])

    def __len__(self) -> int:
        return len(self.arrays["traj_len"])

    def _decode(self, name: str, i: int, flags: int) -> np.ndarray:
        off = self.arrays[f"{name}_offsets"]
        buf = self.arrays[f"{name}_bytes"][off[i]: off[i + 1]]
        img = cv2.imdecode(buf, flags) if len(buf) else None
        if img is None:
            raise ValueError(f"{self.path}: sample {i}: {name} does not decode")
        return img

    def sample(self, i: int) -> Sample:
        a = self.arrays
        image = cv2.cvtColor(self._decode("image", i, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
        mask = self._decode("mask", i, cv2.IMREAD_GRAYSCALE) > 127
        n = int(a["traj_len"][i])
        dist = a["dist"][i]
        model = CAMERA_MODEL_CODES[int(a["camera_model"][i])]
        return Sample(image=image, mask=mask, K=a["K"][i], pitch_deg=float(a["pitch_deg"][i]),
                      height_m=float(a["height_m"][i]), trajectory=a["traj"][i, :n].astype(np.float64),
                      goal=a["goal"][i].astype(np.float64),
                      dist=dist if np.any(dist) or model == "fisheye" else np.zeros(0),
                      roll_deg=float(a["roll_deg"][i]), yaw_deg=float(a["yaw_deg"][i]),
                      camera_xy=(float(a["camera_xy"][i, 0]), float(a["camera_xy"][i, 1])), camera_model=model)


def read_arrays(z: Any, path: Path) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """A shard's meta and arrays from an open ``np.load`` (ValueError naming what is missing or which version);
    a v1 shard gets the v2 camera arrays at their defaults (level, forward pinhole at the origin)."""
    missing = [k for k in ("meta", *Shard.ARRAYS) if k not in z.files]
    if missing:
        raise ValueError(f"{path}: not a {FORMAT_NAME} shard, missing arrays {missing}")
    meta: dict[str, Any] = json.loads(str(z["meta"]))
    version = meta.get("version")
    if meta.get("format") != FORMAT_NAME or isinstance(version, bool) or version not in READABLE_VERSIONS:
        raise ValueError(f"{path}: format {meta.get('format')!r} v{meta.get('version')!r}, expected "
                         f"{FORMAT_NAME} v{' or v'.join(map(str, READABLE_VERSIONS))}")
    arrays = {k: z[k] for k in Shard.ARRAYS}
    s = len(arrays["traj_len"])
    if meta["version"] >= 2:
        missing = [k for k in Shard.V2_ARRAYS if k not in z.files]
        if missing:
            raise ValueError(f"{path}: a v2 shard without arrays {missing}")
        arrays.update({k: z[k] for k in Shard.V2_ARRAYS})
        codes = arrays["camera_model"]
        if codes.dtype.kind not in "iu" or np.any((codes < 0) | (codes >= len(CAMERA_MODEL_CODES))):
            raise ValueError(f"{path}: camera_model must hold integer codes 0 (pinhole) or 1 (fisheye), got "
                             f"{codes.dtype} {np.unique(codes).tolist()}")
    else:
        arrays.update(roll_deg=np.zeros(s), yaw_deg=np.zeros(s), camera_xy=np.zeros((s, 2)),
                      camera_model=np.zeros(s, np.uint8))
    return meta, arrays


def write_index(root: str | Path, description: str = "", **extra: Any) -> Path:
    """Write ``root/dataset.json`` listing every ``shards/*.npz`` (sorted)."""
    root = Path(root)
    shards = sorted(p.relative_to(root).as_posix() for p in (root / "shards").glob("*.npz"))
    index = {"format": FORMAT_NAME, "version": FORMAT_VERSION, "description": description, "shards": shards,
             **extra}
    path = root / "dataset.json"
    path.write_text(json.dumps(index, indent=2) + "\n")
    return path


@dataclass
class DatasetIndex:
    """A dataset root with its shard paths (in index order)."""

    root: Path
    shards: list[Path]
    info: dict[str, Any]

    def label_path(self, shard: Path) -> Path:
        return self.root / "labels" / shard.name


def open_dataset(root: str | Path) -> DatasetIndex:
    root = Path(root)
    path = root / "dataset.json"
    if not path.is_file():
        raise FileNotFoundError(f"{root}: no dataset.json (not a {FORMAT_NAME} dataset)")
    info = json.loads(path.read_text())
    version = info.get("version")
    if info.get("format") != FORMAT_NAME or isinstance(version, bool) or version not in READABLE_VERSIONS:
        raise ValueError(f"{path}: format {info.get('format')!r} v{info.get('version')!r} is not "
                         f"{FORMAT_NAME} v{' or v'.join(map(str, READABLE_VERSIONS))}")
    return DatasetIndex(root=root, shards=[root / s for s in info["shards"]], info=info)
