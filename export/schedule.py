"""DDPM noise schedule and the per-step coefficients of the reverse sampler (written to the manifest).

Squared-cosine betas (``squaredcos_cap_v2``, Nichol & Dhariwal), epsilon prediction, clipped x0, "fixed
small" posterior variance: the settings NoMaD uses with diffusers' ``DDPMScheduler``. Reverse step t:

    x0   = clip(x0_from_xt * x_t - x0_from_eps * eps, -clip, clip)          (Eq. 6, then clipped)
    x_t-1 = mean_x0 * x0 + mean_xt * x_t + std * z,    z ~ N(0, I), std = 0 at t = 0
"""

from __future__ import annotations

import math

import numpy as np

from canonnav.runtime.sampler import DiffusionSchedule

__all__ = ["ddpm_schedule", "diffusion_schedule", "sampler_coefficients"]


def ddpm_schedule(num_steps: int, kind: str = "squaredcos_cap_v2") -> dict[str, np.ndarray]:
    """Betas, alphas and cumulative alphas, each (T,) float64."""
    if kind != "squaredcos_cap_v2":
        raise ValueError(f"unsupported beta schedule {kind!r}")

    def alpha_bar(t: float) -> float:
        return math.cos((t + 0.008) / 1.008 * math.pi / 2) ** 2

    betas = np.array(
        [min(1 - alpha_bar((i + 1) / num_steps) / alpha_bar(i / num_steps), 0.999) for i in range(num_steps)]
    )
    alphas = 1.0 - betas
    return {"betas": betas, "alphas": alphas, "alphas_cumprod": np.cumprod(alphas)}


def sampler_coefficients(schedule: dict[str, np.ndarray]) -> list[dict[str, float]]:
    """One dict per reverse step, in execution order (t = T-1 ... 0)."""
    abar = schedule["alphas_cumprod"]
    steps = []
    for t in range(len(abar) - 1, -1, -1):
        abar_prev = abar[t - 1] if t > 0 else 1.0
        alpha_t = abar[t] / abar_prev
        beta_t = 1.0 - alpha_t
        variance = max((1 - abar_prev) / (1 - abar[t]) * beta_t, 1e-20) if t > 0 else 0.0
        steps.append({
            "timestep": t,
            "x0_from_xt": 1.0 / math.sqrt(abar[t]),
            "x0_from_eps": math.sqrt(1.0 - abar[t]) / math.sqrt(abar[t]),
            "mean_x0": math.sqrt(abar_prev) * beta_t / (1.0 - abar[t]),
            "mean_xt": math.sqrt(alpha_t) * (1.0 - abar_prev) / (1.0 - abar[t]),
            "std": math.sqrt(variance),
        })
    return steps


def diffusion_schedule(num_steps: int, beta_schedule: str, clip_sample_range: float) -> DiffusionSchedule:
    """The manifest's diffusion section: the DDPM schedule and the reverse sampler's coefficients."""
    sched = ddpm_schedule(num_steps, beta_schedule)
    return DiffusionSchedule(
        num_train_timesteps=num_steps, beta_schedule=beta_schedule, prediction_type="epsilon",
        variance_type="fixed_small", clip_sample=True, clip_sample_range=clip_sample_range,
        betas=tuple(sched["betas"].tolist()), alphas_cumprod=tuple(sched["alphas_cumprod"].tolist()),
        sampler=tuple(sampler_coefficients(sched)),
    )
