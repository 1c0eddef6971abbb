"""The diffusion-space normalization: numpy (runtime) and torch (training) twins, and the data fit."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from canonnav.export.config import get_config
from canonnav.export.network import from_diffusion, to_diffusion
from canonnav.runtime.sampler import TrajectoryNormalization
from canonnav.training.normalization import fit_normalization


def _paths(rng: np.random.Generator, n: int = 8) -> np.ndarray:
    heading = np.cumsum(rng.normal(0, 0.2, (n, 16)), axis=1)
    steps = 0.33 * np.stack([np.cos(heading), np.sin(heading)], axis=-1)
    return np.cumsum(steps, axis=1)  # (n, 16, 2) metres


@pytest.mark.parametrize("representation", ["positions", "increments"])
def test_numpy_and_torch_normalizations_agree_and_invert(representation):
    cfg = get_config("tiny", trajectory_representation=representation, diffusion_center=(0.5, -0.1),
                     diffusion_scale=(0.3, 0.7))
    norm = cfg.normalization()
    tau = _paths(np.random.default_rng(0)) / 0.6
    z_np = norm.from_height_normalized(tau)
    z_t = to_diffusion(torch.from_numpy(tau).float(), cfg).numpy()
    np.testing.assert_allclose(z_np, z_t, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(norm.to_height_normalized(z_np), tau, atol=1e-5)
    np.testing.assert_allclose(from_diffusion(torch.from_numpy(z_np), cfg).numpy(), tau, atol=1e-5)


def test_increments_hand_worked():
    """Two waypoints (1, 0), (1.5, 0.5): steps (1, 0), (0.5, 0.5); center (0.5, 0), scale (0.5, 1)."""
    norm = TrajectoryNormalization((0.5, 0.0), (0.5, 1.0), 0.0, "increments")
    z = norm.from_height_normalized(np.array([[1.0, 0.0], [1.5, 0.5]]))
    np.testing.assert_allclose(z, [[1.0, 0.0], [0.0, 0.5]])
    np.testing.assert_allclose(norm.to_height_normalized(z), [[1.0, 0.0], [1.5, 0.5]])
    assert norm.forward_reach(1.0, 2) == pytest.approx(2.0)  # two full steps of center + scale = 1


def test_old_manifests_are_positions_and_a_bad_representation_is_refused():
    old = {"center": [0.0, 0.0], "scale": [13.2, 13.2], "min_camera_height_m": 0.4}
    assert TrajectoryNormalization.from_manifest(old).representation == "positions"
    with pytest.raises(ValueError, match="representation must be one of"):
        TrajectoryNormalization.from_manifest({**old, "representation": "velocities"})


def test_fixed_defaults():
    """Without a fit: positions keep scale N * spacing / h_min = 13.2; increments one step, 0.33 / 0.4."""
    pos = get_config("tiny", trajectory_representation="positions").normalization()
    assert pos.scale == (pytest.approx(13.2), pytest.approx(13.2)) and pos.min_camera_height_m == 0.4
    inc = get_config("tiny", trajectory_representation="increments").normalization()
    assert inc.scale == (pytest.approx(0.825), pytest.approx(0.825)) and inc.min_camera_height_m == 0.4


def test_fit_hand_worked_without_and_with_yaw():
    """Straight paths at h = 0.5 and 1.0: x steps 0.66 and 0.33, y steps 0.

    No yaw, 100th percentile, no margin: center x (0.33 + 0.66) / 2 = 0.495, scale 0.165; y center 0, the
    floor scale 1e-3. Yaw +-15 deg: x steps down to 0.33 cos 15 = 0.3188, y up to 0.66 sin 15 = 0.1708.
    The lowest camera covered: 0.33 / (0.495 + 0.165) = 0.5 m."""
    line = np.stack([0.33 * np.arange(1, 17), np.zeros(16)], axis=-1)
    wp, heights = np.stack([line, line]), np.array([0.5, 1.0])
    cfg = get_config("tiny", trajectory_representation="increments")
    fit = fit_normalization(wp, heights, cfg, max_yaw_deg=0.0, percentile=100.0, margin=1.0)
    assert fit.diffusion_center == pytest.approx((0.495, 0.0), abs=1e-4)
    assert fit.diffusion_scale == pytest.approx((0.165, 0.001), abs=1e-4)
    assert fit.normalization().min_camera_height_m == pytest.approx(0.5, abs=1e-3)
    yawed = fit_normalization(wp, heights, cfg, max_yaw_deg=15.0, percentile=100.0, margin=1.0)
    lo_x = 0.33 * math.cos(math.radians(15))
    assert yawed.diffusion_center[0] == pytest.approx((lo_x + 0.66) / 2, abs=1e-4)
    assert yawed.diffusion_scale[1] == pytest.approx(0.66 * math.sin(math.radians(15)), abs=1e-4)
    with pytest.raises(ValueError, match="waypoints"):
        fit_normalization(wp[:1], heights, cfg)
