"""The diffusion normalization fitted to the training set (issue: no camera wastes most of the range).

For each axis the fit takes a low and a high percentile of the per-waypoint values the denoiser will see
(height-normalized increments or positions, after the augmentation's worst-case yaw and both flips),
centres the range on their midpoint and scales it so the interval, widened by ``margin``, fills [-1, 1].
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from canonnav.export.config import ModelConfig

from .augment import Augmentation, augment_points

__all__ = ["fit_normalization", "diffusion_values"]


def diffusion_values(waypoints: np.ndarray, representation: str) -> np.ndarray:
    """(..., N, 2) height-normalized waypoints -> the (..., N, 2) values that get normalized."""
    if representation == "increments":
        return np.diff(waypoints, axis=-2, prepend=np.zeros_like(waypoints[..., :1, :]))
    return np.asarray(waypoints)


def fit_normalization(waypoints: np.ndarray, scales: np.ndarray, cfg: ModelConfig, max_yaw_deg: float = 0.0,
                      percentile: float = 99.9, margin: float = 1.05) -> ModelConfig:
    """``cfg`` with ``diffusion_center`` / ``diffusion_scale`` fitted to expert waypoints (S, N, 2) metres
    (robot frame, un-augmented) and their scales s (S,) (camera height, or 1 without canonicalization).

    The values are taken at yaw 0 and +-``max_yaw_deg``, each also mirrored (the flip), so every augmented
    draw lies within the fitted range up to the percentile. Returns the new config (center, scale rounded
    to 4 decimals so the manifest reads cleanly)."""
    wp = np.asarray(waypoints, np.float64)
    s = np.asarray(scales, np.float64)
    if wp.ndim != 3 or wp.shape[-1] != 2 or len(wp) != len(s) or not len(wp):
        raise ValueError(f"fit_normalization: waypoints (S, N, 2) with S scales, got {wp.shape} and {s.shape}")
    if not 50.0 < percentile <= 100.0 or not margin >= 1.0:
        raise ValueError(f"fit_normalization: percentile in (50, 100] and margin >= 1, got {percentile}, {margin}")
    tau = wp / s[:, None, None]
    views = []
    for yaw in sorted({0.0, float(max_yaw_deg), -float(max_yaw_deg)}):
        for flip in (False, True):
            views.append(augment_points(tau.reshape(-1, 2), Augmentation(yaw, flip)).reshape(tau.shape))
    values = diffusion_values(np.concatenate(views), cfg.trajectory_representation).reshape(-1, 2)
    lo = np.percentile(values, 100.0 - percentile, axis=0)
    hi = np.percentile(values, percentile, axis=0)
    center = (lo + hi) / 2.0
    half = np.maximum((hi - lo) / 2.0, 1e-3) * margin / cfg.clip_sample_range
    if not np.all(np.isfinite(center)) or not np.all(np.isfinite(half)):
        raise ValueError("fit_normalization: non-finite waypoints in the training set")
    return replace(cfg, diffusion_center=tuple(round(float(v), 4) for v in center),
                   diffusion_scale=tuple(math.ceil(float(v) * 1e4) / 1e4 for v in half))
