"""Training samples: a shard sample plus its pseudo-labels, canonicalized and augmented, as tensors.

Canonicalization goes through the runtime's own code (``canonnav.runtime.canonicalize``), so training and
deployment see identical images. Each item:

    image       (H~, W~, 3) uint8   canonical (or, in the no-canonicalization ablation, resized) image
    valid       (H~, W~) bool       pixels the source camera saw
    goal        (2,)                (r / s, theta), s = camera height (height normalization, Sec. 3.2) or 1 in
                                    the metric ablation (``runtime.canonicalize.prepare_input`` chooses s)
    waypoints   (N, 2)              expert waypoints / s, augmented frame
    sor_target  (2,)                Scope-of-Reach target / s, augmented frame
    scale       ()                  s;  height ()  camera height in metres
    sdf, coll   (Hx, Wy)            label maps in the ORIGINAL robot frame (float32 metres, int8)
    yaw, flip   ()                  augmentation (radians, bool) to map waypoints back onto the maps
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import Dataset

from canonnav.dataset import Shard, camera_from_sample, open_dataset
from canonnav.export.config import ModelConfig
from canonnav.runtime import Camera
from canonnav.runtime.canonicalize import CanonicalCamera, prepare_input
from canonnav.runtime.geometry import goal_to_canonical

from .augment import Augmentation, augment_points, crop_top, flip_canonical, resample_waypoints, top_edge_deg
from .labels import load_labels

__all__ = ["DataConfig", "TrainingDataset", "canonical_camera"]


@dataclass(frozen=True)
class DataConfig:
    """Augmentation switches. (The no-canonicalization ablation is a model property: ``cfg.canonicalize``.)"""

    max_yaw_deg: float = 15.0
    flip_probability: float = 0.5
    augment: bool = True
    # view coverage (``augment.crop_top``): with this probability a sample's image loses top rows, its top edge
    # drawn uniformly between crop_top_min_deg above the horizon and the camera's own; 0 = off (the paper)
    crop_top_probability: float = 0.0
    crop_top_min_deg: float = 0.0

    def __post_init__(self) -> None:
        if not 0.0 <= self.max_yaw_deg < 45.0:
            raise ValueError(f"max_yaw_deg must be in [0, 45), got {self.max_yaw_deg!r}")
        if not 0.0 <= self.flip_probability <= 1.0:
            raise ValueError(f"flip_probability must be in [0, 1], got {self.flip_probability!r}")
        if not 0.0 <= self.crop_top_probability <= 1.0:
            raise ValueError(f"crop_top_probability must be in [0, 1], got {self.crop_top_probability!r}")
        if not -30.0 <= self.crop_top_min_deg <= 60.0:
            raise ValueError(f"crop_top_min_deg must be in [-30, 60] deg, got {self.crop_top_min_deg!r}")


def canonical_camera(cfg: ModelConfig) -> CanonicalCamera:
    return CanonicalCamera(cfg.canonical_fx, cfg.canonical_fy, cfg.canonical_cx, cfg.canonical_cy,
                           cfg.canonical_width, cfg.canonical_height)


@lru_cache(maxsize=8)
def _shard(path: Path) -> Shard:
    return Shard(path)


@lru_cache(maxsize=8)
def _labels(path: Path):
    return load_labels(path)


class TrainingDataset(Dataset):
    """All samples of a ``canonnav-dataset`` (labels required), prepared for ``cfg``."""

    def __init__(self, root: str | Path, cfg: ModelConfig, data: DataConfig | None = None, seed: int = 0) -> None:
        self.index = open_dataset(root)
        self.cfg = cfg
        self.data = data or DataConfig()
        self.canonical = canonical_camera(cfg)
        self.seed = seed
        self.epoch = 0
        self.items: list[tuple[Path, int]] = []
        heights = []
        for shard_path in self.index.shards:
            label_path = self.index.label_path(shard_path)
            if not label_path.is_file():
                raise FileNotFoundError(f"{label_path}: no pseudo-labels; run `canonnav labels {self.index.root}`")
            shard = _shard(shard_path)
            self.items += [(shard_path, i) for i in range(len(shard))]
            heights.append(np.asarray(shard.arrays["height_m"], np.float64))
        self.heights = np.concatenate(heights) if heights else np.zeros(0)  # (len,) camera height of each item, m

    def __len__(self) -> int:
        return len(self.items)

    def expert_waypoints(self, index: int) -> np.ndarray:
        """Item ``index``'s expert waypoints (N, 2), metres, in the camera's ground frame (as the training targets),
        un-augmented (no image is decoded)."""
        shard_path, i = self.items[index]
        a = _shard(shard_path).arrays
        path = a["traj"][i, : int(a["traj_len"][i])].astype(np.float64)
        spacing = self.cfg.waypoint_spacing(float(a["height_m"][i]))
        return resample_waypoints(path, self.cfg.num_waypoints, spacing) - a["camera_xy"][i]

    def set_epoch(self, epoch: int) -> None:
        """Different augmentation draws every epoch, reproducible for a given seed."""
        self.epoch = epoch

    def _augmentation(self, index: int) -> Augmentation:
        if not self.data.augment:
            return Augmentation()
        rng = np.random.default_rng((self.seed, self.epoch, index))
        return Augmentation.draw(rng, self.data.max_yaw_deg, self.data.flip_probability,
                                 self.data.crop_top_probability)

    def _cropped(self, sample, aug: Augmentation):
        """The sample with its image's top rows cut as ``aug.top_crop`` says (``augment.crop_top``)."""
        if aug.top_crop is None:
            return sample
        # an edge already at or below lo asks for a top edge above its own: crop_top cuts nothing
        lo, own = self.data.crop_top_min_deg, top_edge_deg(sample.K, sample.pitch_deg)
        image, K = crop_top(sample.image, sample.K, sample.pitch_deg, lo + aug.top_crop * (own - lo))
        return dataclasses.replace(sample, image=image, K=K)

    def _image(self, image: np.ndarray, camera: Camera, aug: Augmentation) -> tuple[np.ndarray, np.ndarray, float]:
        """The runtime's own input preparation (warp or ablation resize, and the scale s), then the flip."""
        c = self.canonical
        image, valid, scale = prepare_input(image, camera, c, self.cfg.canonicalize, yaw_deg=aug.yaw_deg)
        if aug.flip:
            image, valid = flip_canonical(image, c), flip_canonical(valid, c)
        return image, valid, scale

    def __getitem__(self, index: int) -> dict[str, torch.Tensor]:
        shard_path, i = self.items[index]
        sample = _shard(shard_path).sample(i)
        labels = _labels(self.index.label_path(shard_path))
        aug = self._augmentation(index)
        if not self.cfg.canonicalize:  # yaw needs the rotation of Eq. 3; a flip (and a crop) of a resize is exact
            aug = Augmentation(0.0, aug.flip, aug.top_crop)
        sample = self._cropped(sample, aug)
        image, valid, scale = self._image(sample.image, camera_from_sample(sample), aug)
        cfg = self.cfg
        # resampled in the base frame (the path starts at the robot), then into the camera's ground frame
        waypoints = sample.to_camera_ground(resample_waypoints(sample.trajectory, cfg.num_waypoints,
                                                               cfg.waypoint_spacing(sample.height_m)))
        goal = augment_points(sample.to_camera_ground(sample.goal), aug)
        sor = augment_points(labels.sor_target[i].astype(np.float64), aug)
        return {
            "image": torch.from_numpy(np.ascontiguousarray(image)),
            "valid": torch.from_numpy(np.array(valid, dtype=bool)),  # writable copy of a cached map
            "goal": torch.from_numpy(goal_to_canonical(goal, scale).astype(np.float32)),
            "waypoints": torch.from_numpy((augment_points(waypoints, aug) / scale).astype(np.float32)),
            "sor_target": torch.from_numpy((sor / scale).astype(np.float32)),
            "scale": torch.tensor(scale, dtype=torch.float32),
            "height": torch.tensor(sample.height_m, dtype=torch.float32),
            "sdf": torch.from_numpy(labels.sdf[i].astype(np.float32)),
            "coll": torch.from_numpy(labels.coll[i].astype(np.int8)),
            # the robot in the camera's ground frame, height-normalized and augmented as the waypoints
            "origin": torch.from_numpy((augment_points(sample.to_camera_ground(np.zeros(2)), aug) / scale
                                        ).astype(np.float32)),
            "yaw": torch.tensor(math.radians(aug.yaw_deg), dtype=torch.float32),
            "flip": torch.tensor(aug.flip),
        }
