"""Reverse DDPM sampling, unrolled over the manifest's steps with its precomputed coefficients.

Step j of T (timestep t = T-1-j), with the coefficients of the manifest's ``diffusion.sampler[j]``:

    x0     = clip(x0_from_xt * x_t - x0_from_eps * eps, -r, r)          (Eq. 6, clipped sample)
    x_{t-1} = mean_x0 * x0 + mean_xt * x_t + std * z                     (std = 0 at t = 0)

Noise layout (``(T, B, N, 2)``): ``noise[0]`` is the initial x_T, ``noise[j]`` (j >= 1) the z of step j-1.
The last step adds no noise, so T arrays are needed in all.

The manifest's table is the paper's sampler (DDPM, 10 steps). :meth:`DiffusionSampler.ddim` builds a table of
the same form for DDIM (Song et al. 2021) on the same eps-model: fewer steps, chosen explicitly
(``Planner.load(..., scheduler="ddim", steps=5)``), never silently.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, fields

import numpy as np

__all__ = ["REPRESENTATIONS", "SCHEDULERS", "STEP_KEYS", "DiffusionSampler", "DiffusionSchedule",
           "TrajectoryNormalization", "ddim_timesteps"]


STEP_KEYS = ("x0_from_xt", "x0_from_eps", "mean_x0", "mean_xt", "std")
"""The per-step coefficients of ``diffusion.sampler[j]``, in the order the update uses them."""


SCHEDULERS = ("ddpm", "ddim")
"""ddpm: the manifest's reverse steps (the paper's sampler, the reference); ddim: fewer steps on the same weights."""
REPRESENTATIONS = ("positions", "increments")
"""What the diffusion space holds per waypoint: the height-normalized waypoint itself, or its step from the
previous waypoint (the first from the robot), as NoMaD and the paper's "following prior work" diffuse."""


@dataclass(frozen=True)
class TrajectoryNormalization:
    """z = (v - center) / scale between height-normalized waypoints tau~ and diffusion space.

    ``positions``: v_i = tau~_i.  ``increments``: v_i = tau~_i - tau~_{i-1} (tau~_0 = the robot, 0), so
    tau~ = cumsum(z * scale + center) over the waypoints. With increments the final step's error in z moves
    each waypoint by about one step's scale (~0.4 height units) instead of the whole path's (~13), which is
    what made position-space candidates jagged (see ``export.config.ModelConfig.trajectory_representation``).

    Args:
        center: (2,) offset in height-normalized units.
        scale: (2,) per-axis scale; the diffusion range [-clip, clip] holds |v - center| <= clip * scale.
        min_camera_height_m: cameras below this cannot reach N * spacing inside that range (0: no limit).
        representation: one of ``REPRESENTATIONS``; manifests written before it was recorded are positions.
    """

    center: tuple[float, float]
    scale: tuple[float, float]
    min_camera_height_m: float = 0.0
    representation: str = "positions"

    DESCRIPTION = {
        "positions": "z = (tau_tilde - center) / scale, tau_tilde = waypoints_m / height_m (height normalization)",
        "increments": "z_i = (tau_tilde_i - tau_tilde_{i-1} - center) / scale, tau_tilde_0 = 0, tau_tilde = "
                      "waypoints_m / height_m (height normalization); tau_tilde = cumsum(z * scale + center)",
    }

    def __post_init__(self) -> None:
        for name in ("center", "scale"):
            value = tuple(float(v) for v in getattr(self, name))
            if len(value) != 2 or not all(np.isfinite(value)):
                raise ValueError(f"trajectory_normalization.{name} must be 2 finite numbers, got {value!r}")
            object.__setattr__(self, name, value)
        if min(self.scale) <= 0.0:
            raise ValueError(f"trajectory_normalization.scale must be > 0, got {self.scale!r}")
        if self.representation not in REPRESENTATIONS:
            raise ValueError(f"trajectory_normalization.representation must be one of {REPRESENTATIONS}, "
                             f"got {self.representation!r}")
        object.__setattr__(self, "min_camera_height_m", float(self.min_camera_height_m))

    @classmethod
    def from_manifest(cls, d: dict) -> TrajectoryNormalization:
        return cls(tuple(d["center"]), tuple(d["scale"]), float(d.get("min_camera_height_m", 0.0)),
                   str(d.get("representation", "positions")))

    def to_manifest(self) -> dict:
        return {"description": self.DESCRIPTION[self.representation], "representation": self.representation,
                "center": list(self.center), "scale": list(self.scale),
                "min_camera_height_m": self.min_camera_height_m}

    def to_height_normalized(self, z: np.ndarray) -> np.ndarray:
        """(..., N, 2) diffusion space -> (..., N, 2) tau~ (float32)."""
        v = np.asarray(z, np.float32) * np.asarray(self.scale, np.float32) + np.asarray(self.center, np.float32)
        return np.cumsum(v, axis=-2, dtype=np.float32) if self.representation == "increments" else v

    def from_height_normalized(self, tau: np.ndarray) -> np.ndarray:
        """(..., N, 2) tau~ -> (..., N, 2) diffusion space (float32, unclipped): the inverse."""
        tau = np.asarray(tau, np.float32)
        if self.representation == "increments":
            tau = np.diff(tau, axis=-2, prepend=np.zeros_like(tau[..., :1, :]))
        return (tau - np.asarray(self.center, np.float32)) / np.asarray(self.scale, np.float32)

    def forward_reach(self, clip: float, num_waypoints: int) -> float:
        """Farthest straight-ahead waypoint the range [-clip, clip] represents, height-normalized."""
        step = self.center[0] + clip * self.scale[0]
        return num_waypoints * step if self.representation == "increments" else step


@dataclass(frozen=True)
class DiffusionSchedule:
    """The manifest's ``diffusion`` section: the DDPM schedule and the reverse sampler's per-step coefficients.

    Args:
        num_train_timesteps: T.
        beta_schedule: name of the beta schedule (``squaredcos_cap_v2``).
        prediction_type / variance_type: ``epsilon`` / ``fixed_small`` (the only ones the sampler implements).
        clip_sample, clip_sample_range: the x0 estimate is clipped to [-r, r] when set.
        betas, alphas_cumprod: (T,) each.
        sampler: one dict per reverse step in execution order, keys ``timestep`` and ``STEP_KEYS``.
    """

    num_train_timesteps: int
    beta_schedule: str
    prediction_type: str
    variance_type: str
    clip_sample: bool
    clip_sample_range: float
    betas: tuple[float, ...]
    alphas_cumprod: tuple[float, ...]
    sampler: tuple[dict, ...]

    def __post_init__(self) -> None:
        if self.prediction_type != "epsilon" or self.variance_type != "fixed_small":
            raise ValueError(f"diffusion: the runtime samples epsilon / fixed_small models, got "
                             f"{self.prediction_type!r} / {self.variance_type!r}")
        for i, step in enumerate(self.sampler):
            missing = [k for k in ("timestep", *STEP_KEYS) if k not in step]
            if missing:
                raise ValueError(f"diffusion.sampler[{i}] lacks {missing}")
        if not self.sampler:
            raise ValueError("diffusion.sampler lists no steps")
        if self.sampler[-1]["std"] != 0.0:
            raise ValueError("diffusion.sampler: the last step must add no noise (std 0)")
        object.__setattr__(self, "betas", tuple(float(b) for b in self.betas))
        object.__setattr__(self, "alphas_cumprod", tuple(float(a) for a in self.alphas_cumprod))
        object.__setattr__(self, "sampler", tuple(dict(s) for s in self.sampler))

    @classmethod
    def from_manifest(cls, d: dict) -> DiffusionSchedule:
        return cls(**{f.name: d[f.name] for f in fields(cls)})

    def to_manifest(self) -> dict:
        return {f.name: (list(v) if isinstance(v := getattr(self, f.name), tuple) else v) for f in fields(self)}


@dataclass(frozen=True)
class DiffusionSampler:
    """Per-step coefficients (S, 5) in execution order and the integer timesteps (S,)."""

    timesteps: np.ndarray
    coefficients: np.ndarray  # columns: x0_from_xt, x0_from_eps, mean_x0, mean_xt, std
    clip: float
    scheduler: str = "ddpm"
    eta: float = 0.0  # DDIM's stochasticity (0: deterministic from x_T; 1: DDPM-like posterior noise)

    @classmethod
    def from_schedule(cls, schedule: DiffusionSchedule) -> DiffusionSampler:
        steps = schedule.sampler
        coeffs = np.array([[s[k] for k in STEP_KEYS] for s in steps], dtype=np.float32)
        timesteps = np.array([s["timestep"] for s in steps], dtype=np.int64)
        clip = float(schedule.clip_sample_range) if schedule.clip_sample else float("inf")
        return cls(timesteps=timesteps, coefficients=coeffs, clip=clip)

    @classmethod
    def ddim(cls, schedule: DiffusionSchedule, steps: int, eta: float = 0.0) -> DiffusionSampler:
        """DDIM over ``steps`` of the model's timesteps (``ddim_timesteps``), from its ``alphas_cumprod``.

        Step t -> t' (abar = alphas_cumprod, abar' = 1 after the last step), with x0 clipped as in DDPM and the
        eps consistent with the clipped x0, eps' = (x_t - sqrt(abar) x0) / sqrt(1 - abar) (diffusers'
        ``use_clipped_model_output``; it keeps the update in the table's form):
            sigma = eta sqrt((1 - abar') / (1 - abar)) sqrt(1 - abar / abar'),  c = sqrt(1 - abar' - sigma^2)
            x_t' = sqrt(abar') x0 + c eps' + sigma z
        i.e. mean_x0 = sqrt(abar') - c sqrt(abar) / sqrt(1 - abar), mean_xt = c / sqrt(1 - abar), std = sigma.
        With eta = 1 and every timestep this is the DDPM posterior of ``fixed_small`` variance."""
        if isinstance(eta, bool) or not isinstance(eta, int | float) or not 0.0 <= float(eta) <= 1.0:
            raise ValueError(f"eta must be a number in [0, 1], got {eta!r}")
        abar = np.asarray(schedule.alphas_cumprod, np.float64)
        ts = ddim_timesteps(len(abar), steps)
        rows = []
        for k, t in enumerate(ts):
            a, a_prev = abar[t], (abar[ts[k + 1]] if k + 1 < len(ts) else 1.0)
            sigma = float(eta) * np.sqrt((1 - a_prev) / (1 - a) * (1 - a / a_prev))
            c = np.sqrt(max(1 - a_prev - sigma ** 2, 0.0))
            rows.append([1 / np.sqrt(a), np.sqrt(1 / a - 1), np.sqrt(a_prev) - c * np.sqrt(a) / np.sqrt(1 - a),
                         c / np.sqrt(1 - a), sigma])
        clip = float(schedule.clip_sample_range) if schedule.clip_sample else float("inf")
        return cls(timesteps=np.asarray(ts, np.int64), coefficients=np.asarray(rows, np.float32), clip=clip,
                   scheduler="ddim", eta=float(eta))

    def describe(self) -> dict[str, object]:
        """What samples the plans: scheduler, steps, eta and the timesteps, as ``GET /v1/model`` reports it."""
        return {"scheduler": self.scheduler, "steps": self.num_steps, "eta": self.eta if self.scheduler == "ddim"
                else None, "timesteps": [int(t) for t in self.timesteps]}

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


def ddim_timesteps(num_train_timesteps: int, steps: int) -> list[int]:
    """The ``steps`` timesteps of a DDIM run over a model trained with ``num_train_timesteps``, in execution order:
    "trailing" spacing (Lin et al. 2024; diffusers' ``timestep_spacing="trailing"``), round(T - k T / steps) - 1,
    which starts at the last timestep (pure noise) however few the steps: 10 -> 5 gives [9, 7, 5, 3, 1]."""
    if isinstance(steps, bool) or not isinstance(steps, int) or not 1 <= steps <= num_train_timesteps:
        raise ValueError(f"steps must be an integer in [1, {num_train_timesteps}], got {steps!r}")
    return [int(t) for t in np.round(np.arange(num_train_timesteps, 0, -num_train_timesteps / steps)) - 1]
