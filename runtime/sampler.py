"""Reverse DDPM sampling, unrolled over the manifest's steps with its precomputed coefficients.

Step j of T (timestep t = T-1-j), with the coefficients of ``manifest['diffusion']['sampler'][j]``:

    x0     = clip(x0_from_xt * x_t - x0_from_eps * eps, -r, r)          (Eq. 6, clipped sample)
    x_{t-1} = mean_x0 * x0 + mean_xt * x_t + std * z                     (std = 0 at t = 0)

Noise layout (``(T, B, N, 2)``): ``noise[0]`` is the initial x_T, ``noise[j]`` (j >= 1) the z of step j-1.
The last step adds no noise, so T arrays are needed in all.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

__all__ = ["DiffusionSampler", "TrajectoryNormalization"]


@dataclass(frozen=True)
class TrajectoryNormalization:
    """z = (tau~ - center) / scale between height-normalized waypoints tau~ and diffusion space."""

    center: np.ndarray  # (2,)
    scale: np.ndarray  # (2,)

    @classmethod
    def from_manifest(cls, d: dict) -> TrajectoryNormalization:
        return cls(np.asarray(d["center"], np.float32), np.asarray(d["scale"], np.float32))

    def to_height_normalized(self, z: np.ndarray) -> np.ndarray:
        """(..., 2) diffusion space -> (..., 2) tau~."""
        return z * self.scale + self.center


@dataclass(frozen=True)
class DiffusionSampler:
    """Per-step coefficients (S, 5) in execution order and the integer timesteps (S,)."""

    timesteps: np.ndarray
    coefficients: np.ndarray  # columns: x0_from_xt, x0_from_eps, mean_x0, mean_xt, std
    clip: float

    @classmethod
    def from_manifest(cls, d: dict) -> DiffusionSampler:
        keys = ("x0_from_xt", "x0_from_eps", "mean_x0", "mean_xt", "std")
        steps = d["sampler"]
        coeffs = np.array([[s[k] for k in keys] for s in steps], dtype=np.float32)
        timesteps = np.array([s["timestep"] for s in steps], dtype=np.int64)
        if steps and steps[-1]["std"] != 0.0:
            raise ValueError("manifest sampler: the last step must add no noise (std 0)")
        clip = float(d["clip_sample_range"]) if d.get("clip_sample") else float("inf")
        return cls(timesteps=timesteps, coefficients=coeffs, clip=clip)

    @property
    def num_steps(self) -> int:
        return len(self.timesteps)

    def draw_noise(self, rng: np.random.Generator, batch: int, num_waypoints: int) -> np.ndarray:
        """(T, B, N, 2) standard normal float32 from ``rng``."""
        return rng.standard_normal((self.num_steps, batch, num_waypoints, 2), dtype=np.float32)

    def step(self, j: int, x_t: np.ndarray, eps: np.ndarray, z: np.ndarray | None) -> np.ndarray:
        """One reverse step j on (B, N, 2) arrays."""
        a, b, c_x0, c_xt, std = self.coefficients[j]
        x0 = np.clip(a * x_t - b * eps, -self.clip, self.clip)
        mean = c_x0 * x0 + c_xt * x_t
        return mean if std == 0.0 or z is None else mean + std * z

    def sample(self, denoise: Callable[[np.ndarray, np.ndarray], np.ndarray], noise: np.ndarray,
               on_step: Callable[[int], None] | None = None) -> np.ndarray:
        """Run all steps; ``denoise(x_t (B,N,2), step (B,) int64) -> eps (B,N,2)``. Returns x_0 (B, N, 2)."""
        x = noise[0].astype(np.float32, copy=True)
        for j, t in enumerate(self.timesteps):
            eps = denoise(x, np.full(x.shape[0], t, dtype=np.int64))
            z = noise[j + 1] if j + 1 < len(noise) else None
            x = self.step(j, x, eps, z).astype(np.float32, copy=False)
            if on_step is not None:
                on_step(j)
        return x
