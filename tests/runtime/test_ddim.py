"""The DDIM scheduler: its timesteps and coefficients against hand-worked cases and the DDPM table it must
reduce to, the planner's explicit choice of it, and its refusals."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from canonnav.runtime import Camera, InputError, Planner
from canonnav.runtime.manifest import load_manifest
from canonnav.runtime.sampler import DiffusionSampler, ddim_timesteps


@pytest.fixture(scope="module")
def schedule():
    from canonnav.models import default_model_dir

    return load_manifest(default_model_dir()).diffusion


def test_trailing_timesteps_hand_worked() -> None:
    assert ddim_timesteps(10, 10) == list(range(9, -1, -1))
    assert ddim_timesteps(10, 5) == [9, 7, 5, 3, 1]  # round(10, 8, 6, 4, 2) - 1
    assert ddim_timesteps(10, 4) == [9, 7, 4, 1]  # round(10, 7.5, 5, 2.5) - 1, numpy rounds half to even
    assert ddim_timesteps(10, 1) == [9]
    assert ddim_timesteps(100, 4) == [99, 74, 49, 24]
    for bad in (0, 11, 2.5, True):
        with pytest.raises(ValueError, match="steps must be an integer"):
            ddim_timesteps(10, bad)


def test_ddim_with_every_step_and_eta_1_is_the_manifests_ddpm(schedule) -> None:
    """sigma^2 = (1 - abar') / (1 - abar) (1 - abar / abar') is DDPM's fixed_small posterior variance and the
    mean is its posterior mean: the table must equal the manifest's to float32 rounding."""
    ddpm, ddim = DiffusionSampler.from_schedule(schedule), DiffusionSampler.ddim(schedule, 10, eta=1.0)
    np.testing.assert_array_equal(ddim.timesteps, ddpm.timesteps)
    np.testing.assert_allclose(ddim.coefficients, ddpm.coefficients, rtol=1e-5, atol=1e-7)


def test_a_deterministic_ddim_step_hand_worked(schedule) -> None:
    """eta 0: x_t' = sqrt(abar') x0 + sqrt(1 - abar') eps', eps' = (x_t - sqrt(abar) x0) / sqrt(1 - abar), x0
    the clipped estimate, written out here from alphas_cumprod directly."""
    ddim = DiffusionSampler.ddim(schedule, 5, eta=0.0)
    abar = np.asarray(schedule.alphas_cumprod)
    rng = np.random.default_rng(0)
    x, eps = rng.standard_normal((2, 3, 16, 2)).astype(np.float32) * 0.5
    for j, (t, t_next) in enumerate(zip([9, 7, 5, 3, 1], [7, 5, 3, 1, None], strict=True)):
        a, a_next = abar[t], 1.0 if t_next is None else abar[t_next]
        x0 = np.clip((x - np.sqrt(1 - a) * eps) / np.sqrt(a), -ddim.clip, ddim.clip)
        eps_clipped = (x - np.sqrt(a) * x0) / np.sqrt(1 - a)
        want = np.sqrt(a_next) * x0 + np.sqrt(1 - a_next) * eps_clipped
        np.testing.assert_allclose(ddim.step(j, x, eps, rng.standard_normal(x.shape)), want, rtol=1e-4, atol=1e-5)
    assert ddim.coefficients[:, 4].max() == 0.0  # no noise at eta 0
    last = DiffusionSampler.ddim(schedule, 5, eta=1.0)
    assert last.coefficients[-1, 4] == 0.0 and last.coefficients[0, 4] > 0.0  # the last step adds none


EXAMPLE_CAMERA, EXAMPLE_GOAL = Camera(381.36, 381.36, 319.5, 239.5, 12.0, 0.6), (8.0, 0.5)


@pytest.fixture(scope="module")
def ddim_planner():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return Planner.load(threads=2, warmup=False, scheduler="ddim", steps=5)


def test_the_planner_runs_ddim_when_asked_and_says_so(ddim_planner, default_planner, example_image) -> None:
    assert default_planner.sampler.describe() == {"scheduler": "ddpm", "steps": 10, "eta": None,
                                                  "timesteps": list(range(9, -1, -1))}
    assert ddim_planner.sampler.describe() == {"scheduler": "ddim", "steps": 5, "eta": 0.0,
                                               "timesteps": [9, 7, 5, 3, 1]}
    assert ddim_planner.sampler_mode == "loop"
    plan = ddim_planner.plan(example_image, EXAMPLE_CAMERA, EXAMPLE_GOAL, seed=0)
    assert [k for k in plan.timings_ms if k.startswith("denoise_")] == [f"denoise_{j}" for j in range(5)]
    assert np.isfinite(plan.candidates).all() and plan.candidates.shape == (30, 16, 2)
    with pytest.raises(ValueError, match="noise"):  # its noise has its own T
        ddim_planner.plan(example_image, EXAMPLE_CAMERA, EXAMPLE_GOAL, noise=np.zeros((10, 30, 16, 2), np.float32))


@pytest.mark.parametrize(("kwargs", "field"), [
    ({"scheduler": "ddpm", "steps": 5}, "steps"), ({"scheduler": "ddim"}, "steps"),
    ({"scheduler": "ddim", "steps": 11}, "steps"), ({"scheduler": "ddim", "steps": 5, "eta": 1.5}, "eta"),
    ({"scheduler": "dpm"}, "scheduler"), ({"scheduler": "ddim", "steps": 5, "sampler": "graph"}, "sampler"),
])
def test_bad_scheduler_settings_are_refused_naming_the_field(kwargs, field) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with pytest.raises(InputError) as info:
            Planner.load(warmup=False, **kwargs)
    assert info.value.field == field
