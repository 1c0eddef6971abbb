"""Demonstration datasets in ``canonnav-dataset`` v1: many worlds x many cameras per world x expert samples.

Each (world, camera) pair is one platform and one shard: a camera drawn from ``CameraRanges`` (hFoV,
pitch, height: cross-platform demonstrations) renders ``samples_per_camera`` views from poses along expert
paths; each sample stores the RGB image, the traversability mask (segmentation render), K, pitch,
height, the expert path to the goal in the robot frame (points every ``spacing_m`` from the robot) and
the goal. Poses start on the expert's path with heading noise, so the data shows recoveries too; with
``recovery_fraction`` > 0 that share of the samples starts close to an obstacle and facing it (a robot that
drifted into clutter), with the expert's way out as the trajectory.
"""

from __future__ import annotations

import json
import logging
import math
import multiprocessing as mp
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from canonnav.dataset import Footprint, Sample, write_index, write_shard

from .camera import CameraConfig
from .expert import SDF_CAP_M, Expert, ExpertConfig, GoalField, polyline_length, resample_polyline
from .presets import PRESETS, TRAINING_RIGS
from .robot import to_robot_frame
from .routes import heading_at
from .worlds import FAMILIES, make_world

__all__ = ["MIN_CAMERA_HEIGHT_M", "PRESETS", "TRAINING_RIGS", "CameraRanges", "GenerateConfig", "world_seed",
           "generate_world", "generate_dataset", "preset"]

log = logging.getLogger(__name__)


MIN_CAMERA_HEIGHT_M = 0.4
"""Lowest default camera height: the default ``min_camera_height_m`` of training (``canonnav train
--min-camera-height``, export ``ModelConfig``), which refuses lower cameras unless told otherwise. The
shipped default model was trained on 0.3-1.0 m (``--height-range 0.3 1.0``) before this was aligned."""


@dataclass(frozen=True)
class CameraRanges:
    """Uniform ranges the cameras are drawn from (lo <= hi each)."""

    hfov_deg: tuple[float, float] = (60.0, 110.0)
    pitch_deg: tuple[float, float] = (-5.0, 25.0)
    height_m: tuple[float, float] = (MIN_CAMERA_HEIGHT_M, 1.0)

    def __post_init__(self) -> None:
        for name in ("hfov_deg", "pitch_deg", "height_m"):
            lo, hi = (float(v) for v in getattr(self, name))
            if not lo <= hi:
                raise ValueError(f"{name} range must be (lo, hi) with lo <= hi, got {getattr(self, name)!r}")
            object.__setattr__(self, name, (lo, hi))
        CameraConfig(self.hfov_deg[0], self.pitch_deg[0], self.height_m[0])  # validates both ends
        CameraConfig(self.hfov_deg[1], self.pitch_deg[1], self.height_m[1])

    def draw(self, rng: np.random.Generator) -> CameraConfig:
        return CameraConfig(*(round(float(rng.uniform(*r)), 3) for r in (self.hfov_deg, self.pitch_deg,
                                                                          self.height_m)))


@dataclass(frozen=True)
class GenerateConfig:
    """What to generate and how the samples are drawn."""

    families: tuple[str, ...] = ("outdoor",)
    worlds: int = 4  # per family
    cameras_per_world: int = 4
    samples_per_camera: int = 32
    seed: int = 0
    resolution: tuple[int, int] = (320, 240)
    ranges: CameraRanges = CameraRanges()
    # Fixed platforms instead of drawn cameras: camera k of every world is rigs[k % len(rigs)].
    rigs: tuple[CameraConfig, ...] = ()
    preset: str | None = None  # the named recipe this config came from (``PRESETS``), for the record
    goal_range_m: tuple[float, float] = (2.0, 20.0)  # expert path length to the goal
    heading_noise_deg: float = 15.0
    goals_per_world: int = 8
    # Recovery starts: share of samples that start ``recovery_clearance_m`` (lo, hi) beyond the robot
    # radius from the nearest obstacle, heading toward it within +-``recovery_heading_deg``.
    recovery_fraction: float = 0.0
    recovery_clearance_m: tuple[float, float] = (0.03, 0.5)
    recovery_heading_deg: float = 60.0
    expert: ExpertConfig = field(default_factory=ExpertConfig)

    def __post_init__(self) -> None:
        bad = [f for f in self.families if f not in FAMILIES]
        if bad or not self.families:
            raise ValueError(f"families must be among {FAMILIES}, got {self.families!r}")
        for name in ("worlds", "cameras_per_world", "samples_per_camera", "goals_per_world"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)!r}")
        if not 0.0 <= self.recovery_fraction <= 1.0:
            raise ValueError(f"recovery_fraction must be in [0, 1], got {self.recovery_fraction!r}")
        lo, hi = (float(v) for v in self.recovery_clearance_m)
        if not 0.0 <= lo < hi:
            raise ValueError(f"recovery_clearance_m must be (lo, hi) with 0 <= lo < hi, "
                             f"got {self.recovery_clearance_m!r}")
        object.__setattr__(self, "recovery_clearance_m", (lo, hi))
        if not 0.0 <= self.recovery_heading_deg <= 180.0:
            raise ValueError(f"recovery_heading_deg must be in [0, 180], got {self.recovery_heading_deg!r}")


def preset(name: str, **overrides: Any) -> GenerateConfig:
    """The ``GenerateConfig`` of preset ``name`` with field overrides (e.g. ``worlds=2`` for a small copy)."""
    if name not in PRESETS:
        raise ValueError(f"unknown preset {name!r}; choose one of {tuple(PRESETS)}")
    return GenerateConfig(**{**PRESETS[name], **overrides, "preset": name})


def world_seed(seed: int, family: str, index: int) -> int:
    """The seed of world ``index`` of ``family`` in a dataset generated with ``seed``."""
    return int(np.random.SeedSequence([int(seed), FAMILIES.index(family), int(index), 0x51D]).generate_state(1)[0])


def _expert_path(expert: Expert, start: np.ndarray, field: GoalField, cfg: GenerateConfig) -> np.ndarray | None:
    """The expert's smoothed, resampled path (M, 2) world from ``start`` (2,) down ``field``; None when there is
    none or its length is outside ``cfg.goal_range_m``. Draws nothing from the rng."""
    lo, hi = cfg.goal_range_m
    raw = expert.raw_path(start, field)
    if raw is None:
        return None
    path = resample_polyline(expert.smooth(raw), expert.config.spacing_m)
    return path if lo <= polyline_length(path) <= hi else None


def _draw_pose(expert: Expert, fields: list[GoalField], rng: np.random.Generator, cfg: GenerateConfig):
    """(pose, path (M, 2) world, goal (2,)) of one sample; None when no draw fits."""
    lo, hi = cfg.goal_range_m
    f = fields[int(rng.integers(len(fields)))]
    ok = np.flatnonzero(np.isfinite(f.cost) & expert.allowed.ravel() & (f.cost >= lo) & (f.cost <= 2.0 * hi))
    if len(ok) == 0:
        return None
    node = int(rng.choice(ok))
    start = expert.centre(node) + rng.uniform(-0.3, 0.3, 2) * expert.config.resolution_m
    path = _expert_path(expert, start, f, cfg)
    if path is None:
        return None
    noise = np.clip(rng.normal(0.0, cfg.heading_noise_deg), -2 * cfg.heading_noise_deg, 2 * cfg.heading_noise_deg)
    yaw = heading_at(path, 0.0) + np.radians(noise)
    return (float(start[0]), float(start[1]), float(yaw)), path, f.goal


def _draw_recovery_pose(expert: Expert, fields: list[GoalField], rng: np.random.Generator, cfg: GenerateConfig):
    """(pose, path (M, 2) world, goal (2,)) of a recovery sample: a start close to an obstacle, facing it
    within +-``recovery_heading_deg``; None when no draw fits."""
    f = fields[int(rng.integers(len(fields)))]
    clear = expert.sdf.ravel() - expert.config.robot_radius_m
    near = np.flatnonzero((clear >= cfg.recovery_clearance_m[0]) & (clear <= cfg.recovery_clearance_m[1]))
    if len(near) == 0:
        return None
    res = expert.config.resolution_m
    start = expert.centre(int(rng.choice(near))) + rng.uniform(-0.5, 0.5, 2) * res
    if expert.world.distance(start[None], cap_m=1.0)[0] <= expert.config.robot_radius_m:
        return None  # the jitter moved the disc into the obstacle
    path = _expert_path(expert, start, f, cfg)
    if path is None:
        return None
    # toward the nearest obstacle: down the distance field's gradient (central differences, one cell)
    d = np.array([[res, 0.0], [-res, 0.0], [0.0, res], [0.0, -res]]) + start
    g = expert.world.distance(d, cap_m=SDF_CAP_M)
    toward = -np.array([g[0] - g[1], g[2] - g[3]])
    if not np.hypot(*toward) > 1e-9:
        return None
    yaw = math.atan2(toward[1], toward[0]) + math.radians(rng.uniform(-1.0, 1.0) * cfg.recovery_heading_deg)
    return (float(start[0]), float(start[1]), float(yaw)), path, f.goal


def generate_world(cfg: GenerateConfig, family: str, index: int, out: Path, progress=None) -> dict[str, Any]:
    """Every shard of one world; returns its record (seed, shards, samples, seconds)."""
    from .render import WorldRenderer

    t0 = time.perf_counter()
    seed = world_seed(cfg.seed, family, index)
    world = make_world(family, seed)
    expert = Expert(world, cfg.expert)
    rng = np.random.default_rng(np.random.SeedSequence([int(cfg.seed), FAMILIES.index(family), int(index), 1]))
    fields = [f for g in expert.free_points(rng, cfg.goals_per_world, 0.2) if (f := expert.field(g)) is not None]
    footprint = Footprint("disc", radius_m=cfg.expert.robot_radius_m)
    shards, count = [], 0
    with WorldRenderer(world, *cfg.resolution) as renderer:
        for k in range(cfg.cameras_per_world):
            mount = cfg.rigs[k % len(cfg.rigs)] if cfg.rigs else cfg.ranges.draw(rng)
            cam = mount.camera(*cfg.resolution)
            samples = []
            for _ in range(cfg.samples_per_camera * 20):
                if len(samples) == cfg.samples_per_camera:
                    break
                recovery = cfg.recovery_fraction > 0 and rng.random() < cfg.recovery_fraction
                drawn = (_draw_recovery_pose if recovery else _draw_pose)(expert, fields, rng, cfg)
                if drawn is None:
                    continue
                pose, path, goal = drawn
                frame = renderer.render(pose, cam)
                samples.append(Sample(image=frame.rgb, mask=frame.mask, K=cam.K(), pitch_deg=mount.pitch_deg,
                                      height_m=mount.height_m, trajectory=to_robot_frame(path, pose),
                                      goal=to_robot_frame(goal, pose), dist=np.asarray(cam.dist or (), float),
                                      roll_deg=cam.roll_deg, yaw_deg=cam.yaw_deg, camera_xy=(cam.x_m, cam.y_m),
                                      camera_model=cam.camera_model))
                if progress is not None:
                    progress(1)
            if not samples:
                log.warning("%s world %d camera %d: no sample could be drawn", family, index, k)
                continue
            name = f"{family}_w{index:05d}_c{k:02d}"
            write_shard(out / "shards" / f"{name}.npz", samples, footprint, platform=f"sim-{name}",
                        episode=name, family=family, world_seed=seed, camera=mount.to_json(),
                        generator="canonnav.sim")
            shards.append(name)
            count += len(samples)
    return {"family": family, "index": index, "world_seed": seed, "shards": shards, "samples": count,
            "seconds": time.perf_counter() - t0}


def _worker(job: tuple[GenerateConfig, str, int, str]) -> dict[str, Any]:
    cfg, family, index, out = job
    return generate_world(cfg, family, index, Path(out))


def generate_dataset(cfg: GenerateConfig, out: str | Path, workers: int = 1, progress: bool = True,
                     overwrite: bool = False, use_ray: bool = False) -> dict[str, Any]:
    """Write ``out/shards/*.npz`` and ``out/dataset.json``; returns the generator record kept in the index.
    ``use_ray``: one Ray task per world in the connected Ray session (``canonnav.cluster.ray_session``), whose
    workers must see ``out`` (a shared filesystem on a cluster); the shards equal the serial run's."""
    out = Path(out)
    if (out / "dataset.json").exists() and not overwrite:
        raise FileExistsError(f"{out}/dataset.json exists (pass overwrite=True / --overwrite to replace it)")
    if overwrite:  # stale shards of an earlier run would otherwise be indexed too
        for fam in cfg.families:
            for old in (out / "shards").glob(f"{fam}_w*_c*.npz"):
                old.unlink()
    jobs = [(cfg, fam, i, str(out)) for fam in cfg.families for i in range(cfg.worlds)]
    total = len(jobs) * cfg.cameras_per_world * cfg.samples_per_camera
    t0 = time.perf_counter()
    records = []
    with tqdm(total=total, desc="generate", unit="sample", disable=not progress) as bar:
        if use_ray:
            from canonnav.cluster import ray_map

            for _, rec in ray_map(_worker, [(job,) for job in jobs], "generate (ray)", "world", progress=False):
                records.append(rec)
                bar.update(rec["samples"])
        elif workers <= 1:
            for job in jobs:
                records.append(generate_world(job[0], job[1], job[2], out, progress=bar.update))
        else:
            with mp.get_context("spawn").Pool(workers) as pool:
                for rec in pool.imap_unordered(_worker, jobs):
                    records.append(rec)
                    bar.update(rec["samples"])
    wall = time.perf_counter() - t0
    records.sort(key=lambda r: (r["family"], r["index"]))
    samples = sum(r["samples"] for r in records)
    info = {"config": json.loads(json.dumps(asdict(cfg))), "worlds": records, "samples": samples,
            "wall_s": round(wall, 2), "samples_per_s": round(samples / wall, 2) if wall > 0 else None}
    write_index(out, description=f"canonnav.sim demonstrations: {', '.join(cfg.families)}, seed {cfg.seed}",
                generator=info)
    return info
