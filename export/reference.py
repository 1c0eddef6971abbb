"""Torch eager reference of one plan's network part, with a Python sampling loop.

Used by the ONNX parity tests (same injected noise, same canonical image) and by ``canonnav-export bench``
to time torch eager side by side with onnxruntime.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import torch

from .network import CanonNav, from_diffusion
from .schedule import ddpm_schedule, sampler_coefficients

__all__ = ["TorchPlan", "torch_plan"]


@dataclass
class TorchPlan:
    """Network outputs of one plan (height-normalized), as numpy arrays."""

    f_image: np.ndarray  # (1, C_I, H_p, W_p)
    f_cond: np.ndarray  # (1, D)
    sor_mean: np.ndarray  # (1, 2)
    sor_std: np.ndarray  # (1, 2)
    waypoints: np.ndarray  # (B, N, 2) height-normalized tau~
    q: np.ndarray  # (B, N)
    timings_ms: dict[str, float] = field(default_factory=dict)


@torch.no_grad()
def torch_plan(net: CanonNav, canonical_image: np.ndarray, goal_tilde: np.ndarray, noise: np.ndarray) -> TorchPlan:
    """canonical_image (H~, W~, 3) uint8, goal_tilde (2,) = (r/h, theta), noise (T, B, N, 2) -> TorchPlan.

    The reverse DDPM loop is written out in torch from the schedule (not from the runtime's code).
    """
    cfg = net.cfg
    times: dict[str, float] = {}
    t0 = time.perf_counter()
    image = torch.from_numpy(np.ascontiguousarray(canonical_image))[None]
    goal = torch.as_tensor(goal_tilde, dtype=torch.float32)[None]
    f_image, f_cond = net.encoder(image, goal)
    t1 = time.perf_counter()
    times["encoder"] = (t1 - t0) * 1e3
    sor_mean, sor_std = net.sor_head(f_cond)
    steps = sampler_coefficients(ddpm_schedule(cfg.num_diffusion_steps, cfg.beta_schedule))
    z = torch.from_numpy(np.asarray(noise, np.float32))
    x = z[0].clone()
    cond = f_cond.expand(x.shape[0], -1)
    t2 = time.perf_counter()
    for j, s in enumerate(steps):
        eps = net.denoiser(x, torch.full((x.shape[0],), s["timestep"], dtype=torch.int64), cond)
        x0 = (s["x0_from_xt"] * x - s["x0_from_eps"] * eps).clamp(-cfg.clip_sample_range, cfg.clip_sample_range)
        x = s["mean_x0"] * x0 + s["mean_xt"] * x
        if s["std"] > 0:
            x = x + s["std"] * z[j + 1]
    t3 = time.perf_counter()
    times["denoise_all"] = (t3 - t2) * 1e3
    waypoints = from_diffusion(x, cfg)  # the manifest's trajectory_normalization
    q = net.traversability(waypoints, f_image)
    times["traversability"] = (time.perf_counter() - t3) * 1e3
    times["total"] = (time.perf_counter() - t0) * 1e3
    arrays = (t.float().numpy() for t in (f_image, f_cond, sor_mean, sor_std, waypoints, q))  # bf16 under autocast
    return TorchPlan(*arrays, timings_ms=times)
