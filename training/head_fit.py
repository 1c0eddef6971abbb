"""The traversability head's training loop: a fresh head fit with L_trav's BCE on collected paths (Sec. 3.3)."""

from __future__ import annotations

import time
from typing import Any

import numpy as np
import torch
from tqdm import tqdm

from canonnav.export.config import ModelConfig
from canonnav.export.network import TraversabilityHead

from . import losses as L
from .head_data import HeadData
from .refit_config import RefitConfig

__all__ = ["head_q", "fit_head"]


def head_q(head: TraversabilityHead, hd: HeadData, idx: np.ndarray) -> torch.Tensor:
    """q (len(idx), N) of the torch head on the paths ``idx``."""
    return hd.per_image(idx, lambda p, f: head(torch.from_numpy(p), torch.from_numpy(f)),
                        torch.empty(len(idx), hd.paths.shape[1]))


def _pools(hd: HeadData) -> tuple[np.ndarray, dict[int, np.ndarray]]:
    """The training samples (S',) and, per sample, the indices of its paths."""
    by_image: dict[int, list[int]] = {}
    for j in hd.select(False):
        by_image.setdefault(int(hd.image[j]), []).append(j)
    return np.array(sorted(by_image)), {s: np.array(v) for s, v in by_image.items()}


def _draw(rng: np.random.Generator, images: np.ndarray, pools: dict[int, np.ndarray], rc: RefitConfig) -> np.ndarray:
    """One step's path indices: ``paths_per_image`` paths of each of ``images_per_step`` samples."""
    pick = rng.choice(images, size=min(rc.images_per_step, len(images)), replace=False)
    return np.concatenate([rng.choice(pools[s], size=min(rc.paths_per_image, len(pools[s])), replace=False)
                           for s in pick])


def fit_head(cfg: ModelConfig, hd: HeadData, rc: RefitConfig, max_minutes: float | None = None,
             progress: bool = True) -> tuple[TraversabilityHead, dict[str, Any]]:
    """A fresh head trained with L_trav's BCE on the paths of the non-held-out samples."""
    torch.manual_seed(rc.seed)
    head = TraversabilityHead(cfg)
    opt = torch.optim.Adam(head.parameters(), lr=rc.lr)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, rc.steps)
    rng = np.random.default_rng(rc.seed + 1)
    images, pools = _pools(hd)
    t0, losses = time.perf_counter(), []
    head.train()
    for _ in tqdm(range(rc.steps), desc="fit", unit="step", disable=not progress):
        idx = _draw(rng, images, pools, rc)
        loss = L.traversability_loss(head_q(head, hd, idx), torch.from_numpy(hd.targets[idx]))
        opt.zero_grad()
        loss.backward()
        opt.step()
        sched.step()
        losses.append(float(loss.detach()))
        if max_minutes is not None and time.perf_counter() - t0 > 60 * max_minutes:
            break
    head.eval()
    return head, {"steps": len(losses), "minutes": (time.perf_counter() - t0) / 60,
                  "final_loss": float(np.mean(losses[-50:])) if losses else None}
