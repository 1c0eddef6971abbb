"""The training loop: AdamW with two learning rates, EMA, checkpoints, metrics, optional DDP (torchrun).

Single-process CPU training is the default. Under ``torchrun`` (WORLD_SIZE > 1) it initialises the process
group (gloo on CPU, nccl on GPU), shards the data with a DistributedSampler and wraps the network in
DistributedDataParallel; rank 0 writes checkpoints and metrics.
"""

from __future__ import annotations

import csv
import json
import logging
import os
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.distributed as dist
from torch.utils.data import DataLoader, DistributedSampler

from canonnav.export.config import ModelConfig
from canonnav.export.network import CanonNav

from .bev import BevGrid
from .checkpoint import latest_checkpoint, load_weights, save_checkpoint
from .data import DataConfig, TrainingDataset
from .ema import EMA
from .labels import load_labels
from .normalization import fit_normalization
from .objective import Objective, ObjectiveConfig

__all__ = ["TrainConfig", "camera_height_report", "fit_to_dataset", "train"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class TrainConfig:
    """Optimisation settings (Supplementary S2.2 defaults where the paper gives them)."""

    epochs: int = 70
    batch_size: int = 256  # total over all processes
    lr_lora: float = 1e-4
    lr: float = 5e-3
    weight_decay: float = 1e-6
    grad_clip: float = 1.0
    ema_max_decay: float = 0.9999
    ema_power: float = 0.75
    backbone: str = "lora"  # "lora": (pretrained) DINOv3 + LoRA; "scratch": full backbone trained from init
    backbone_weights: str | None = None
    num_workers: int = 0
    seed: int = 0
    max_steps: int | None = None
    max_minutes: float | None = None  # stop (and checkpoint) after this much wall-clock training time
    log_every: int = 10
    checkpoint_every: int = 0  # steps; 0 = at the end of each epoch
    # Train although some cameras sit below the model's min_camera_height_m (see ``camera_height_report``).
    allow_low_cameras: bool = False
    # Fit the diffusion normalization to the training set (``normalization.fit_normalization``) unless the
    # model config already carries one; False keeps the config's fixed defaults.
    fit_normalization: bool = True
    objective: ObjectiveConfig = field(default_factory=ObjectiveConfig)
    data: DataConfig = field(default_factory=DataConfig)

    def __post_init__(self) -> None:
        if self.backbone not in ("lora", "scratch"):
            raise ValueError(f"backbone must be 'lora' or 'scratch', got {self.backbone!r}")
        for name in ("epochs", "batch_size"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)!r}")


def _distributed() -> tuple[int, int]:
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world > 1 and not dist.is_initialized():
        dist.init_process_group("nccl" if torch.cuda.is_available() else "gloo")
    return (dist.get_rank(), world) if world > 1 else (0, 1)


def _build(cfg: ModelConfig, tc: TrainConfig) -> CanonNav:
    torch.manual_seed(tc.seed)
    net = CanonNav(cfg, backbone_weights=tc.backbone_weights, lora=tc.backbone == "lora")
    if tc.backbone == "scratch":
        for p in net.encoder.backbone.parameters():
            p.requires_grad_(True)
    return net


def _optimizer(net: CanonNav, tc: TrainConfig) -> torch.optim.AdamW:
    lora = [p for n, p in net.named_parameters() if p.requires_grad and "lora_" in n]
    rest = [p for n, p in net.named_parameters() if p.requires_grad and "lora_" not in n]
    groups = [{"params": rest, "lr": tc.lr, "name": "rest"}]
    if lora:
        groups.append({"params": lora, "lr": tc.lr_lora, "name": "lora"})
    return torch.optim.AdamW(groups, weight_decay=tc.weight_decay)


def camera_height_report(dataset: TrainingDataset, cfg: ModelConfig, allow: bool = False) -> dict[str, Any]:
    """Samples whose camera sits below the normalization's ``min_camera_height_m``; refuses them unless ``allow``.

    Below that height the diffusion range (``cfg.normalization()``, height-normalized) cannot hold a straight
    path of N * spacing metres: training clips those samples' far waypoints and the exported model raises a
    ``CameraRangeWarning`` on such cameras. Without ``allow`` a ValueError names the counts and the ways out;
    with it they are logged as a warning. The returned counts go into the run's config.json.
    """
    if not cfg.canonicalize:  # metric targets: the range does not depend on the camera height
        return {"min_camera_height_m": None, "below": 0, "clipped": 0}
    norm = cfg.normalization()
    h_min = norm.min_camera_height_m
    low = np.flatnonzero(dataset.heights < h_min)
    clipped = sum(int(np.abs(norm.from_height_normalized(dataset.expert_waypoints(i) / dataset.heights[i])).max()
                      > cfg.clip_sample_range) for i in low)
    report = {"min_camera_height_m": h_min, "below": len(low), "clipped": clipped,
              "lowest_m": float(dataset.heights.min()) if len(dataset) else None}
    if len(low):
        shards = len({dataset.items[i][0] for i in low})
        why = (f"{len(low)} of {len(dataset)} samples ({shards} shard(s)) have cameras below the diffusion range's "
               f"min_camera_height_m {h_min:g} m (lowest {report['lowest_m']:g} m); {clipped} of them have waypoints "
               f"beyond the diffusion range, which training clips, and the model will warn on such cameras")
        if not allow:
            raise ValueError(f"{why}. Pass --min-camera-height {report['lowest_m']:g} (or lower), drop those "
                             "shards, or pass --allow-low-cameras to train on them anyway")
        log.warning("%s (--allow-low-cameras)", why)
    return report


def fit_to_dataset(dataset: TrainingDataset, cfg: ModelConfig, tc: TrainConfig) -> ModelConfig:
    """``cfg`` with the diffusion normalization fitted to the dataset's expert waypoints (all samples)."""
    waypoints = np.stack([dataset.expert_waypoints(i) for i in range(len(dataset))])
    scales = dataset.heights if cfg.canonicalize else np.ones(len(dataset))
    yaw = tc.data.max_yaw_deg if tc.data.augment and cfg.canonicalize else 0.0
    return fit_normalization(waypoints, scales, cfg, max_yaw_deg=yaw)


def label_grid(dataset: TrainingDataset) -> BevGrid:
    """The one BEV grid of all the dataset's label files (ValueError when they differ)."""
    grids = {BevGrid.from_meta(load_labels(dataset.index.label_path(s)).meta) for s in dataset.index.shards}
    if len(grids) != 1:
        raise ValueError(f"label maps of {dataset.index.root} use {len(grids)} different BEV grids; relabel")
    return grids.pop()


class _Metrics:
    def __init__(self, path: Path, enabled: bool) -> None:
        self.path, self.enabled, self.writer, self.file = path, enabled, None, None

    def write(self, row: dict) -> None:
        if not self.enabled:
            return
        if self.writer is None:
            new = not self.path.exists()
            self.file = open(self.path, "a", newline="")  # noqa: SIM115 - kept open for the run
            self.writer = csv.DictWriter(self.file, fieldnames=list(row))
            if new:
                self.writer.writeheader()
        self.writer.writerow(row)
        self.file.flush()


def train(data_root: str | Path, run: str | Path, cfg: ModelConfig, tc: TrainConfig) -> Path:
    """Train on ``data_root`` into ``run`` (resuming from its latest checkpoint); returns the last checkpoint."""
    rank, world = _distributed()
    run = Path(run)
    dataset = TrainingDataset(data_root, cfg, tc.data, seed=tc.seed)
    saved = run / "config.json"
    if saved.is_file():  # resume with the normalization the run started with, whatever the data says now
        before = ModelConfig.from_dict(json.loads(saved.read_text())["model"])
        cfg = replace(cfg, diffusion_center=before.diffusion_center, diffusion_scale=before.diffusion_scale)
    elif tc.fit_normalization and cfg.diffusion_scale is None:
        cfg = fit_to_dataset(dataset, cfg, tc)
    log.info("diffusion normalization: %s", cfg.normalization().to_manifest())
    heights = camera_height_report(dataset, cfg, tc.allow_low_cameras)
    grid = label_grid(dataset)
    net = _build(cfg, tc)
    optimizer = _optimizer(net, tc)
    ema = EMA(net, tc.ema_max_decay, tc.ema_power)
    step, start_epoch = 0, 0
    last = latest_checkpoint(run)
    if last is not None:
        net.load_state_dict(load_weights(last / "model.safetensors"))
        ema.model.load_state_dict(load_weights(last / "ema.safetensors"))
        optimizer.load_state_dict(torch.load(last / "optimizer.pt", weights_only=True))
        state = json.loads((last / "state.json").read_text())
        step, start_epoch, ema.step = state["step"], state["epoch"] + 1, state["ema_step"]
        log.info("resumed %s at step %d (epoch %d)", last, step, start_epoch)
    if rank == 0:
        run.mkdir(parents=True, exist_ok=True)
        summary = {"root": str(Path(data_root).resolve()), "samples": len(dataset),
                   "shards": len(dataset.index.shards), "info": dataset.index.info.get("description", ""),
                   "generator": dataset.index.info.get("generator", {}).get("config"), "camera_heights": heights}
        (run / "config.json").write_text(json.dumps(
            {"model": cfg.to_dict(), "train": asdict(tc), "data_summary": summary}, indent=2, default=str))
    objective = Objective(net, tc.objective, grid)
    model = torch.nn.parallel.DistributedDataParallel(objective) if world > 1 else objective
    sampler = DistributedSampler(dataset, world, rank, shuffle=True, seed=tc.seed) if world > 1 else None
    loader = DataLoader(dataset, batch_size=max(1, tc.batch_size // world), shuffle=sampler is None,
                        sampler=sampler, num_workers=tc.num_workers, drop_last=len(dataset) >= tc.batch_size,
                        generator=torch.Generator().manual_seed(tc.seed + start_epoch))
    metrics = _Metrics(run / "metrics.csv", rank == 0)
    gen = torch.Generator().manual_seed(tc.seed * 1000 + rank + step)
    ckpt = last
    deadline = None if tc.max_minutes is None else time.monotonic() + 60.0 * tc.max_minutes
    for epoch in range(start_epoch, tc.epochs):
        dataset.set_epoch(epoch)
        if sampler is not None:
            sampler.set_epoch(epoch)
        step, done = _epoch(model, net, ema, optimizer, loader, metrics, gen, tc, epoch, step, rank, deadline)
        if rank == 0 and (tc.checkpoint_every == 0 or done):
            ckpt = save_checkpoint(run, step, net, ema.model, optimizer,
                                   {"epoch": epoch, "ema_step": ema.step})
        if done:
            break
    if world > 1:
        dist.barrier()
    return ckpt if ckpt is not None else run


def _epoch(model, net, ema, optimizer, loader, metrics, gen, tc: TrainConfig, epoch: int,
           step: int, rank: int, deadline: float | None = None) -> tuple[int, bool]:
    from tqdm import tqdm

    bar = tqdm(loader, desc=f"epoch {epoch + 1}/{tc.epochs}", disable=rank != 0, leave=False)
    model.train()
    for batch in bar:
        t0 = time.perf_counter()
        loss, terms = model(batch, gen)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_([p for p in net.parameters() if p.requires_grad], tc.grad_clip)
        optimizer.step()
        decay = ema.update(net)
        step += 1
        bar.set_postfix(loss=f"{terms['total']:.3f}")
        if step % tc.log_every == 0 or step == 1:
            metrics.write({"step": step, "epoch": epoch, "ema_decay": round(decay, 6),
                           "seconds": round(time.perf_counter() - t0, 4), **{k: round(v, 6) for k, v in terms.items()}})
        if tc.checkpoint_every and step % tc.checkpoint_every == 0 and rank == 0:
            save_checkpoint(Path(metrics.path).parent, step, net, ema.model, optimizer,
                            {"epoch": epoch, "ema_step": ema.step})
        if tc.max_steps is not None and step >= tc.max_steps:
            return step, True
        if deadline is not None and time.monotonic() >= deadline:
            return step, True
    return step, False
