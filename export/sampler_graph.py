"""The whole reverse DDPM loop as one graph: (f_cond, noise) -> x_0, ten U-Net passes unrolled.

Two kinds of work repeat inside a plan and are done once here:
- the FiLM parameters of every residual block depend only on (k, f_cond), shared by all B candidates:
  they are computed for the T steps in one batched pass (reading each FiLM weight matrix once per plan,
  not once per step), and each step's single row broadcasts over the candidates;
- the T session calls of the per-step loop become one.

The update is the runtime sampler's (``canonnav.runtime.sampler``), with the manifest's coefficients as
constants: x0 = clip(a x_t - b eps, -r, r); x_{t-1} = c x0 + d x_t + s z. ``noise`` is (T, B, N, 2) in the
runtime's layout (noise[0] = x_T, noise[j] the z of step j - 1), so both paths draw the same plan.
"""

from __future__ import annotations

import torch
from torch import nn

from canonnav.runtime.sampler import STEP_KEYS, DiffusionSchedule

from .unet import ConditionalUnet1D

__all__ = ["UnrolledSampler"]


class UnrolledSampler(nn.Module):
    """f_cond (1, D), noise (T, B, N, 2) -> x_0 (B, N, 2) in diffusion space."""

    def __init__(self, unet: ConditionalUnet1D, schedule: DiffusionSchedule) -> None:
        super().__init__()
        self.unet = unet
        steps = schedule.sampler
        self.register_buffer("timesteps", torch.tensor([s["timestep"] for s in steps], dtype=torch.int64),
                             persistent=False)
        self.coefficients = [tuple(float(s[k]) for k in STEP_KEYS) for s in steps]
        self.clip = float(schedule.clip_sample_range) if schedule.clip_sample else float("inf")

    def forward(self, f_cond: torch.Tensor, noise: torch.Tensor) -> torch.Tensor:
        t = self.timesteps.shape[0]
        films = self.unet.films(self.timesteps, f_cond.expand(t, -1))  # per block (T, 2C): once per plan
        x = noise[0]
        for j, (a, b, c_x0, c_xt, std) in enumerate(self.coefficients):
            eps = self.unet.forward_with_films(x, [f[j: j + 1] for f in films])
            x0 = torch.clamp(a * x - b * eps, -self.clip, self.clip)
            x = c_x0 * x0 + c_xt * x
            if std != 0.0:
                x = x + std * noise[j + 1]
        return x
