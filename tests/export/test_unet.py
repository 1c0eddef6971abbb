"""1D U-Net denoiser: the Conv1d, Conv2d and batch-folded layouts agree; shapes, conditioning, step embedding."""

from __future__ import annotations

import math

import pytest
import torch

from canonnav.export.config import get_config
from canonnav.export.unet import ConditionalUnet1D, ExpMish, SinusoidalStepEmbedding, conv1d_state_to_conv2d

TINY = get_config("tiny")
N = TINY.num_waypoints


def _unet(layout: str, seed: int = 0) -> ConditionalUnet1D:
    torch.manual_seed(seed)
    net = ConditionalUnet1D(TINY, layout=layout).eval()
    gen = torch.Generator().manual_seed(seed + 100)
    with torch.no_grad():  # GroupNorm starts at (1, 0): give it non-trivial affine values too
        for m in net.modules():
            if isinstance(m, torch.nn.GroupNorm):
                m.weight.copy_(1.0 + 0.2 * torch.randn(m.weight.shape, generator=gen))
                m.bias.copy_(0.2 * torch.randn(m.bias.shape, generator=gen))
    return net


def _inputs(batch: int, steps, seed: int = 1):
    gen = torch.Generator().manual_seed(seed)
    sample = torch.randn(batch, N, 2, generator=gen)
    step = torch.as_tensor(steps, dtype=torch.int64).expand(batch).clone()
    f_cond = torch.randn(batch, TINY.cond_dim, generator=gen)
    return sample, step, f_cond


@pytest.mark.parametrize("layout", ["conv2d", "folded"])
def test_layouts_are_the_same_function(layout):
    net1 = _unet("conv1d")
    net2 = ConditionalUnet1D(TINY, layout=layout).eval()
    net2.load_state_dict(conv1d_state_to_conv2d(net1.state_dict()))  # strict: every key and shape fits
    for steps in ([0, 4, 9], [9, 9, 9], [1, 2, 3], [0, 0, 0]):
        sample, step, f_cond = _inputs(3, steps, seed=sum(steps))
        with torch.no_grad():
            out1, out2 = net1(sample, step, f_cond), net2(sample, step, f_cond)
        assert out1.std() > 1e-2  # a non-degenerate function
        torch.testing.assert_close(out2, out1, atol=1e-5, rtol=0)


def test_conv2d_state_adds_unit_height_to_conv_kernels_only():
    state = _unet("conv1d").state_dict()
    mapped = conv1d_state_to_conv2d(state)
    assert mapped.keys() == state.keys()
    for key, value in state.items():
        if value.ndim == 3:
            assert mapped[key].shape == (value.shape[0], value.shape[1], 1, value.shape[2])
            assert torch.equal(mapped[key][:, :, 0, :], value)
        else:
            assert mapped[key] is value


@pytest.mark.parametrize("layout", ["conv1d", "conv2d", "folded"])
@pytest.mark.parametrize("batch", [1, 30])
def test_output_shape(layout, batch):
    net = _unet(layout)
    sample, step, f_cond = _inputs(batch, 5)
    with torch.no_grad():
        out = net(sample, step, f_cond)
    assert out.shape == (batch, N, 2)
    assert out.dtype == torch.float32
    assert torch.isfinite(out).all()


def test_batch_elements_are_independent():
    """GroupNorm normalizes per sample: element i's output depends only on element i's inputs."""
    net = _unet("folded")
    sample, _, f_cond = _inputs(4, 0)
    step = torch.tensor([0, 3, 7, 9])
    with torch.no_grad():
        whole = net(sample, step, f_cond)
        for i in range(4):
            alone = net(sample[i : i + 1], step[i : i + 1], f_cond[i : i + 1])
            torch.testing.assert_close(alone, whole[i : i + 1], atol=1e-5, rtol=0)


def test_step_and_condition_change_the_output():
    net = _unet("folded")
    sample, step, f_cond = _inputs(2, 3)
    with torch.no_grad():
        base = net(sample, step, f_cond)
        other_step = net(sample, torch.full_like(step, 8), f_cond)
        shift = torch.randn(f_cond.shape, generator=torch.Generator().manual_seed(9))
        other_cond = net(sample, step, f_cond + shift)
        other_sample = net(sample.flip(1), step, f_cond)
    for changed in (other_step, other_cond, other_sample):
        assert (changed - base).abs().max() > 1e-3


def test_step_embedding_hand_values():
    emb = SinusoidalStepEmbedding(8)
    out = emb(torch.tensor([0, 1, 7]))
    assert out.shape == (3, 8)
    # step 0: sin part 0, cos part 1
    assert torch.equal(out[0, :4], torch.zeros(4))
    assert torch.equal(out[0, 4:], torch.ones(4))
    # frequencies 10000^(-i/(half-1)), i = 0..3: 1, 10000^(-1/3), 10000^(-2/3), 1e-4
    freqs = [10000.0 ** (-i / 3) for i in range(4)]
    for row, k in ((1, 1), (2, 7)):
        want = [math.sin(k * f) for f in freqs] + [math.cos(k * f) for f in freqs]
        torch.testing.assert_close(out[row], torch.tensor(want), atol=1e-6, rtol=0)


def test_step_embedding_distinguishes_all_diffusion_steps():
    emb = SinusoidalStepEmbedding(TINY.step_embed_dim)(torch.arange(TINY.num_diffusion_steps))
    assert emb.shape == (TINY.num_diffusion_steps, TINY.step_embed_dim)
    gaps = torch.cdist(emb, emb) + torch.eye(TINY.num_diffusion_steps) * 1e3
    assert gaps.min() > 0.5


def test_paper_unet_channels():
    """Table S1: 2 -> 128 -> 256 -> 512 -> 256 -> 128 -> 2, conditioned on k and f_cond (768) per block."""
    cfg = get_config("paper")
    with torch.device("meta"):
        net = ConditionalUnet1D(cfg)
    assert [res1.block1[0].out_channels for res1, _, _ in net.down] == [128, 256, 512]
    assert [res1.block1[0].out_channels for res1, _, _ in net.up] == [256, 128]
    assert net.final[-1].out_channels == 2
    assert net.down[0][0].film[1].in_features == cfg.step_embed_dim + 768


def test_exp_mish_equals_mish():
    x = torch.cat([torch.linspace(-100.0, 100.0, 20001), torch.tensor([-3e38, 3e38, 0.0, 19.99, 20.0, 20.01])])
    ours, ref = ExpMish()(x), torch.nn.functional.mish(x)
    assert torch.isfinite(ours).all()
    torch.testing.assert_close(ours, ref, atol=2e-6, rtol=2e-6)


def test_unknown_layout_is_refused():
    with pytest.raises(ValueError, match="layout 'nchw'"):
        ConditionalUnet1D(TINY, layout="nchw")
