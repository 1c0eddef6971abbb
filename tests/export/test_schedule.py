"""DDPM schedule and reverse sampler against diffusers' DDPMScheduler (independent implementation).

The exporter's ``sampler_coefficients`` feed the numpy runtime's ``DiffusionSampler``; the pair must reproduce
``DDPMScheduler.step`` (NoMaD's settings) step by step when the same variance noise is injected.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from canonnav.export.schedule import ddpm_schedule, diffusion_schedule, sampler_coefficients
from canonnav.runtime.sampler import DiffusionSampler

T = 10
SHAPE = (4, 16, 2)  # (B, N, 2)


@pytest.fixture
def scheduler():
    from diffusers import DDPMScheduler

    return DDPMScheduler(
        num_train_timesteps=T,
        beta_schedule="squaredcos_cap_v2",
        clip_sample=True,
        clip_sample_range=1.0,
        prediction_type="epsilon",
        variance_type="fixed_small",
    )


@pytest.fixture
def sampler() -> DiffusionSampler:
    return DiffusionSampler.from_schedule(diffusion_schedule(T, "squaredcos_cap_v2", 1.0))


def _z_like_diffusers(seed: int, shape=SHAPE) -> torch.Tensor:
    """The variance noise ``DDPMScheduler.step`` draws (on CPU its randn_tensor is torch.randn)."""
    return torch.randn(shape, generator=torch.Generator().manual_seed(seed), dtype=torch.float32)


def test_schedule_matches_diffusers(scheduler):
    ours = ddpm_schedule(T)
    np.testing.assert_allclose(ours["betas"], scheduler.betas.numpy(), atol=1e-6, rtol=0)
    np.testing.assert_allclose(ours["alphas"], scheduler.alphas.numpy(), atol=1e-6, rtol=0)
    np.testing.assert_allclose(ours["alphas_cumprod"], scheduler.alphas_cumprod.numpy(), atol=1e-6, rtol=0)


def test_schedule_closed_form():
    """abar_t = f((t+1)/T) / f(0), f(s) = cos^2((s + 0.008)/1.008 pi/2); the last beta is capped at 0.999."""
    def f(s):
        return math.cos((s + 0.008) / 1.008 * math.pi / 2) ** 2

    abar = ddpm_schedule(T)["alphas_cumprod"]
    for t in range(T - 1):
        assert abar[t] == pytest.approx(f((t + 1) / T) / f(0.0), rel=1e-12)
    assert ddpm_schedule(T)["betas"][-1] == pytest.approx(0.999, abs=1e-15)
    assert abar[-1] == pytest.approx(abar[-2] * 0.001, rel=1e-9)
    assert np.all(np.diff(abar) < 0) and abar[0] < 1.0


def test_unknown_schedule_is_rejected():
    with pytest.raises(ValueError, match="'linear'"):
        ddpm_schedule(T, kind="linear")


def test_coefficients_follow_eq6():
    """Eq. 6: tau_0 = (tau_k - sqrt(1 - abar) eps) / sqrt(abar), in execution order t = T-1 ... 0."""
    abar = ddpm_schedule(T)["alphas_cumprod"]
    steps = sampler_coefficients(ddpm_schedule(T))
    assert [s["timestep"] for s in steps] == list(range(T - 1, -1, -1))
    for s in steps:
        a = abar[s["timestep"]]
        assert s["x0_from_xt"] == pytest.approx(1.0 / math.sqrt(a), rel=1e-12)
        assert s["x0_from_eps"] == pytest.approx(math.sqrt(1.0 - a) / math.sqrt(a), rel=1e-12)
        if s["timestep"] > 0:
            assert s["std"] > 0.0
        else:
            assert s["std"] == 0.0


def test_last_step_returns_clipped_x0(sampler):
    """t = 0: abar_prev = 1 gives mean_x0 = 1, mean_xt = 0, std = 0, so x_{-1} = clip(x0) and z is ignored."""
    last = sampler_coefficients(ddpm_schedule(T))[-1]
    assert last["timestep"] == 0
    assert last["std"] == 0.0
    assert last["mean_x0"] == pytest.approx(1.0, abs=1e-12)
    assert last["mean_xt"] == pytest.approx(0.0, abs=1e-12)

    rng = np.random.default_rng(0)
    x_t, eps, z = (rng.standard_normal(SHAPE).astype(np.float32) for _ in range(3))
    x0 = np.clip(last["x0_from_xt"] * x_t - last["x0_from_eps"] * eps, -1.0, 1.0)
    np.testing.assert_allclose(sampler.step(T - 1, x_t, eps, z), x0, atol=1e-6, rtol=0)
    np.testing.assert_array_equal(sampler.step(T - 1, x_t, eps, z), sampler.step(T - 1, x_t, eps, None))


@pytest.mark.parametrize("j", range(T))
def test_each_step_matches_diffusers(scheduler, sampler, j):
    t = T - 1 - j
    abar = float(scheduler.alphas_cumprod[t])
    gen = torch.Generator().manual_seed(100 + j)
    # x_t from a known x0 in [-1.5, 1.5]: the predicted x0 is clipped for some entries and not others.
    x0_true = 3.0 * torch.rand(SHAPE, generator=gen) - 1.5
    eps = torch.randn(SHAPE, generator=gen)
    x_t = (math.sqrt(abar) * x0_true + math.sqrt(1 - abar) * eps).float()

    seed = 1000 + j
    want = scheduler.step(eps, t, x_t, generator=torch.Generator().manual_seed(seed)).prev_sample
    z = _z_like_diffusers(seed)
    got = sampler.step(j, x_t.numpy(), eps.numpy(), z.numpy())
    np.testing.assert_allclose(got, want.numpy(), atol=1e-5, rtol=0)
    if t > 0:  # the injected noise is really used: a different z gives a different x_{t-1}
        assert np.abs(sampler.step(j, x_t.numpy(), eps.numpy(), -z.numpy()) - got).max() > 1e-3


def _fake_eps(x: np.ndarray, t: int) -> np.ndarray:
    """A deterministic stand-in for the denoiser, (B, N, 2) -> (B, N, 2)."""
    return np.tanh(0.8 * x[..., ::-1] + 0.05 * t) + 0.3 * np.roll(x, 1, axis=1)


def test_full_loop_matches_diffusers(scheduler, sampler):
    seed = 7
    gen = torch.Generator().manual_seed(seed)
    x = torch.randn(SHAPE, generator=gen)  # x_T, then one variance draw per step with t > 0
    for t in range(T - 1, -1, -1):
        eps = torch.from_numpy(_fake_eps(x.numpy(), t).astype(np.float32))
        x = scheduler.step(eps, t, x, generator=gen).prev_sample

    replay = torch.Generator().manual_seed(seed)
    noise = torch.stack([torch.randn(SHAPE, generator=replay) for _ in range(T)]).numpy()  # (T, B, N, 2)
    steps = []

    def denoise(x_t: np.ndarray, step: np.ndarray) -> np.ndarray:
        assert step.shape == (SHAPE[0],) and step.dtype == np.int64 and len(set(step.tolist())) == 1
        steps.append(int(step[0]))
        return _fake_eps(x_t, int(step[0])).astype(np.float32)

    ours = sampler.sample(denoise, noise)
    assert steps == list(range(T - 1, -1, -1))
    assert ours.dtype == np.float32 and ours.shape == SHAPE
    assert np.abs(ours).max() <= 1.0  # the last step returns the clipped x0
    np.testing.assert_allclose(ours, x.numpy(), atol=1e-5, rtol=0)
