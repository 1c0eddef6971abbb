"""The accuracy gate of a fast mode: plans of a candidate planner against the fp32 four-graph reference.

Both planners see the same scenes (image, camera, goal) and the same injected sampler noise, so every
difference is the arithmetic's. Per scene: whether the same candidate is selected, the selected path's
largest waypoint distance, and each candidate's largest waypoint distance to its fp32 twin. A fast mode
passes when (trained weights):

- the same candidate is selected in at least ``min_agreement`` of the scenes (95 %);
- where it is, the selected path stays within ``max_path_dev_m`` (5 cm) of fp32 in every scene;
- the median candidate deviation is at most ``max_median_candidate_dev_m`` (2 cm).

Random weights hide quantization error (a random ViT is close to identity), so the figures of an untrained
model are reported beside the noise floor (two fp32 runs that differ only in thread count), not gated.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from canonnav.dataset import Shard, camera_from_sample, open_dataset
from canonnav.runtime import Camera, InputError, Planner
from canonnav.runtime.camera_file import load_camera_file
from canonnav.runtime.imagefile import read_frame

__all__ = ["GateThresholds", "Scene", "compare_planners", "gate_scenes", "passes"]

log = logging.getLogger(__name__)
EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


@dataclass(frozen=True)
class Scene:
    """One planning input: image (H, W, 3) uint8 RGB, its camera and a goal (m, robot frame)."""

    name: str
    image: np.ndarray
    camera: Camera
    goal: tuple[float, float]


@dataclass(frozen=True)
class GateThresholds:
    """Args: min_agreement: fraction of scenes with the same selected candidate; max_path_dev_m: selected
    path, largest waypoint distance, every agreeing scene; max_median_candidate_dev_m: median over all
    candidates of their largest waypoint distance."""

    min_agreement: float = 0.95
    max_path_dev_m: float = 0.05
    max_median_candidate_dev_m: float = 0.02


def example_scenes() -> list[Scene]:
    """The shipped examples (``examples/*.png`` with their ``.json`` camera and goal; every field of the
    camera file, lens model and mount included)."""
    out = []
    for cam_path in sorted(EXAMPLES.glob("*.json")):
        image_path = cam_path.with_suffix(".png")
        if not image_path.is_file():
            continue
        image = read_frame(image_path)
        camera, goal = load_camera_file(cam_path, frame_size=(image.shape[1], image.shape[0]))
        if goal is None:
            raise InputError("goal", f"{cam_path}: an example needs a goal")
        out.append(Scene(image_path.stem, image, camera, goal))
    return out


def gate_scenes(data: str | Path | None, limit: int | None = None, examples: bool = True) -> list[Scene]:
    """The examples (unless ``examples=False``) plus every sample of the canonnav dataset ``data`` with its
    recorded goal, up to ``limit`` scenes."""
    scenes = example_scenes() if examples else []
    if data is not None:
        for shard_path in open_dataset(data).shards:
            shard = Shard(shard_path)
            for i in range(len(shard)):
                s = shard.sample(i)
                scenes.append(Scene(f"{shard_path.stem}/{i}", s.image, camera_from_sample(s),
                                    (float(s.goal[0]), float(s.goal[1]))))
    return scenes[:limit] if limit is not None else scenes


def compare_planners(reference: Planner, candidate: Planner, scenes: list[Scene], seed: int = 0) -> dict[str, Any]:
    """Figures of ``candidate`` against ``reference`` under the same noise (seeded per scene)."""
    agree, path_dev, cand_dev = [], [], []
    for k, scene in enumerate(scenes):
        noise = reference.sampler.draw_noise(np.random.default_rng(seed + k), reference.num_candidates,
                                             reference.num_waypoints)
        a = reference.plan(scene.image, scene.camera, scene.goal, noise=noise, warn=False)
        b = candidate.plan(scene.image, scene.camera, scene.goal, noise=noise, warn=False)
        dev = np.linalg.norm(a.candidates - b.candidates, axis=-1).max(axis=-1)  # (B,) largest waypoint distance
        cand_dev.extend(dev.tolist())
        agree.append(a.selected == b.selected)
        if a.selected == b.selected:
            path_dev.append(float(dev[a.selected]))
    return {
        "scenes": len(scenes), "agreement": float(np.mean(agree)),
        "selected_path_dev_m": {"max": max(path_dev, default=0.0), "median": float(np.median(path_dev or [0.0]))},
        "candidate_dev_m": {"median": float(np.median(cand_dev)), "p95": float(np.percentile(cand_dev, 95)),
                            "max": float(np.max(cand_dev))},
    }


def passes(figures: dict[str, Any], thresholds: GateThresholds = GateThresholds()) -> tuple[bool, list[str]]:
    """Whether ``compare_planners`` figures pass; the reasons when they do not."""
    why = []
    if figures["agreement"] < thresholds.min_agreement:
        why.append(f"same candidate selected in {figures['agreement']:.1%} of scenes < {thresholds.min_agreement:.0%}")
    if figures["selected_path_dev_m"]["max"] > thresholds.max_path_dev_m:
        why.append(f"selected path moved {figures['selected_path_dev_m']['max']:.3f} m > {thresholds.max_path_dev_m} m")
    if figures["candidate_dev_m"]["median"] > thresholds.max_median_candidate_dev_m:
        why.append(f"median candidate deviation {figures['candidate_dev_m']['median']:.3f} m > "
                   f"{thresholds.max_median_candidate_dev_m} m")
    return not why, why
