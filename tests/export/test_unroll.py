"""``unroll.unroll_denoiser``: T copies of ``denoiser.onnx`` with shared weights plan what the per-step loop plans."""

from __future__ import annotations

import numpy as np
import onnx
import onnxruntime as ort
import pytest

from canonnav.export.unroll import unroll_denoiser
from canonnav.models import default_model_dir
from canonnav.runtime.manifest import load_manifest
from canonnav.runtime.sampler import DiffusionSampler


@pytest.fixture(scope="module")
def unrolled():
    m = load_manifest(default_model_dir())
    sampler = DiffusionSampler.from_schedule(m.diffusion)
    denoiser = onnx.load(str(m.graph_path("denoiser")))
    return m, sampler, denoiser, unroll_denoiser(denoiser, sampler, m.num_candidates, m.num_waypoints)


def test_unrolled_sampler_matches_the_per_step_loop(unrolled) -> None:
    m, sampler, denoiser, model = unrolled
    loop = ort.InferenceSession(denoiser.SerializeToString(), providers=["CPUExecutionProvider"])
    graph = ort.InferenceSession(model.SerializeToString(), providers=["CPUExecutionProvider"])
    rng = np.random.default_rng(3)
    cond_dim = loop.get_inputs()[2].shape[1]
    for _ in range(3):
        noise = sampler.draw_noise(rng, m.num_candidates, m.num_waypoints)
        f_cond = rng.standard_normal((1, cond_dim)).astype(np.float32)
        want = sampler.sample(lambda x, t, f=f_cond: loop.run(None, {"sample": x, "step": t[:1], "f_cond": f})[0],
                              noise)
        got = graph.run(None, {"f_cond": f_cond, "noise": noise})[0]
        assert got.shape == want.shape == (m.num_candidates, m.num_waypoints, 2)
        np.testing.assert_allclose(got, want, atol=2e-6, rtol=0)  # measured: 3e-7 (kernel fusion order)


def test_unrolled_sampler_shares_the_weights(unrolled) -> None:
    _, sampler, denoiser, model = unrolled
    weights = {i.name for i in denoiser.graph.initializer}
    copies = [i.name for i in model.graph.initializer if i.name in weights]
    assert sorted(copies) == sorted(weights)  # each weight once, not once per step
    assert len(model.graph.node) > sampler.num_steps * len(denoiser.graph.node)
    assert model.ByteSize() < 2 * denoiser.ByteSize()


def test_unroll_refuses_a_graph_that_is_not_a_denoiser(unrolled) -> None:
    m, sampler, denoiser, _ = unrolled
    other = onnx.ModelProto()
    other.CopyFrom(denoiser)
    other.graph.input[1].name = "timestep"
    with pytest.raises(ValueError, match="sample, step, f_cond"):
        unroll_denoiser(other, sampler, m.num_candidates, m.num_waypoints)
