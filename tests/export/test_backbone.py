"""DINOv3 backbone: official-weight loading (Meta release .pth and Hugging Face dir), LoRA, features.

The reference is transformers' own ``DINOv3ViTModel`` with random weights, written out in each checkpoint
format. Random init hides loader bugs (layer scale 1e-5 makes blocks near-identity, zero biases make a
swapped bias invisible, peft's B = 0 makes a LoRA merge trivially exact), so every test perturbs them first.
"""

from __future__ import annotations

import copy
import dataclasses
import math

import pytest
import torch
from transformers import DINOv3ViTModel

from canonnav.export.backbone import Backbone, load_dinov3_weights, vit_config
from canonnav.export.config import get_config

TINY = get_config("tiny")
RELEASE_NAME = "dinov3_vits16plus_pretrain_lvd1689m-test.pth"


def _perturb(module: torch.nn.Module, seed: int) -> None:
    """Give every base parameter a non-trivial random value (LoRA parameters are left alone)."""
    gen = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for name, p in module.named_parameters():
            if "lora_" in name:
                continue
            noise = torch.randn(p.shape, generator=gen)
            if "lambda1" in name or ("norm" in name and name.endswith("weight")):
                p.copy_(1.0 + 0.1 * noise)  # layer scales and LayerNorm gains ~ N(1, 0.1)
            elif name.endswith("bias"):
                p.copy_(0.1 * noise)
            elif p.ndim >= 2 and "token" not in name:
                p.copy_(noise / math.sqrt(p[0].numel()))  # weights: unit-gain 1/sqrt(fan_in)
            else:
                p.copy_(noise)  # cls, register and mask tokens


def _source_vit(cfg=TINY, seed: int = 0) -> DINOv3ViTModel:
    vit = DINOv3ViTModel(vit_config(cfg)).eval()
    _perturb(vit, seed)
    return vit


def _release_state_dict(vit: DINOv3ViTModel, mask_token_3d: bool = False) -> dict[str, torch.Tensor]:
    """``vit``'s weights in the layout of the original dinov3 repo (``DinoVisionTransformer.state_dict()``).

    The release stores ``mask_token`` as (1, C); ``mask_token_3d=True`` writes HF's (1, 1, C) instead.
    """
    sd = {k: v.detach().clone() for k, v in vit.state_dict().items()}
    c = vit.config.hidden_size
    head_dim = c // vit.config.num_attention_heads
    base = vit.config.rope_theta
    periods_exponent = 2 * torch.arange(head_dim // 4, dtype=torch.float32) / (head_dim // 2)
    out = {
        "cls_token": sd["embeddings.cls_token"],
        "mask_token": sd["embeddings.mask_token"] if mask_token_3d else sd["embeddings.mask_token"][0],
        "storage_tokens": sd["embeddings.register_tokens"],
        "patch_embed.proj.weight": sd["embeddings.patch_embeddings.weight"],
        "patch_embed.proj.bias": sd["embeddings.patch_embeddings.bias"],
        "rope_embed.periods": base ** periods_exponent,
    }
    for i in range(vit.config.num_hidden_layers):
        hf, og = f"model.layer.{i}.", f"blocks.{i}."
        att = hf + "attention."
        bias_mask = torch.ones(3 * c)
        bias_mask[c : 2 * c] = 0.0
        out.update({
            og + "norm1.weight": sd[hf + "norm1.weight"],
            og + "norm1.bias": sd[hf + "norm1.bias"],
            og + "attn.qkv.weight": torch.cat(
                [sd[att + "q_proj.weight"], sd[att + "k_proj.weight"], sd[att + "v_proj.weight"]]
            ),
            og + "attn.qkv.bias": torch.cat(
                [sd[att + "q_proj.bias"], torch.zeros(c), sd[att + "v_proj.bias"]]
            ),
            og + "attn.qkv.bias_mask": bias_mask,
            og + "attn.proj.weight": sd[att + "o_proj.weight"],
            og + "attn.proj.bias": sd[att + "o_proj.bias"],
            og + "ls1.gamma": sd[hf + "layer_scale1.lambda1"],
            og + "norm2.weight": sd[hf + "norm2.weight"],
            og + "norm2.bias": sd[hf + "norm2.bias"],
            # SwiGLUFFN: w3(silu(w1 x) * w2 x)
            og + "mlp.w1.weight": sd[hf + "mlp.gate_proj.weight"],
            og + "mlp.w1.bias": sd[hf + "mlp.gate_proj.bias"],
            og + "mlp.w2.weight": sd[hf + "mlp.up_proj.weight"],
            og + "mlp.w2.bias": sd[hf + "mlp.up_proj.bias"],
            og + "mlp.w3.weight": sd[hf + "mlp.down_proj.weight"],
            og + "mlp.w3.bias": sd[hf + "mlp.down_proj.bias"],
            og + "ls2.gamma": sd[hf + "layer_scale2.lambda1"],
        })
    out["norm.weight"], out["norm.bias"] = sd["norm.weight"], sd["norm.bias"]
    return out


def _pixels(batch: int = 2, seed: int = 1) -> torch.Tensor:
    gen = torch.Generator().manual_seed(seed)
    return torch.randn(batch, 3, TINY.canonical_height, TINY.canonical_width, generator=gen)


@torch.no_grad()
def _reference_features(vit: DINOv3ViTModel, pixels: torch.Tensor, layers) -> list[torch.Tensor]:
    """The source model's own forward: hidden_states[i] is block i's output (1-based), then the final norm."""
    out = vit(pixels, output_hidden_states=True)
    b, _, h, w = pixels.shape
    p = vit.config.patch_size
    prefix = 1 + vit.config.num_register_tokens
    feats = []
    for i in layers:
        tokens = vit.norm(out.hidden_states[i])[:, prefix:]  # (B, HpWp, C)
        feats.append(tokens.reshape(b, h // p, w // p, -1).permute(0, 3, 1, 2))  # (B, C, Hp, Wp)
    return feats


def _assert_same_parameters(backbone: Backbone, vit: DINOv3ViTModel) -> None:
    got, want = backbone.vit.state_dict(), vit.state_dict()
    assert set(got) == set(want)
    for key, value in want.items():
        assert torch.equal(got[key], value), key


def _assert_same_features(backbone: Backbone, vit: DINOv3ViTModel, cfg=TINY) -> None:
    pixels = _pixels()
    with torch.no_grad():
        got = backbone.eval()(pixels)
    want = _reference_features(vit, pixels, cfg.backbone.feature_layers)
    assert len(got) == len(want)
    for g, w in zip(got, want, strict=True):
        torch.testing.assert_close(g, w, atol=1e-5, rtol=0)


# --- (a) original Meta release format ------------------------------------------------------------------


@pytest.mark.parametrize("feature_layers", [(1, 2, 3, 4), (2, 3)])
def test_release_checkpoint_loads_exactly(tmp_path, feature_layers):
    cfg = get_config("tiny", backbone=dataclasses.replace(TINY.backbone, feature_layers=feature_layers))
    vit = _source_vit(cfg)
    path = tmp_path / RELEASE_NAME
    # 3-D mask token here; the release's own 2-D one is tested below.
    torch.save(_release_state_dict(vit, mask_token_3d=True), path)

    backbone = Backbone(cfg, weights=path, lora=False)
    _assert_same_parameters(backbone, vit)
    _assert_same_features(backbone, vit, cfg)

    fresh = DINOv3ViTModel(vit_config(cfg))
    load_dinov3_weights(fresh, path)
    for key, value in vit.state_dict().items():
        assert torch.equal(fresh.state_dict()[key], value), key


def test_release_checkpoint_with_2d_mask_token(tmp_path):
    vit = _source_vit()
    state = _release_state_dict(vit)
    assert state["mask_token"].shape == (1, TINY.backbone.hidden_size)  # as DinoVisionTransformer stores it
    path = tmp_path / RELEASE_NAME
    torch.save(state, path)
    backbone = Backbone(TINY, weights=path, lora=False)
    _assert_same_parameters(backbone, vit)


# --- (b) Hugging Face directory -------------------------------------------------------------------------


def test_hf_directory_loads_exactly(tmp_path):
    vit = _source_vit(seed=3)
    vit.save_pretrained(tmp_path / "hf")
    backbone = Backbone(TINY, weights=tmp_path / "hf", lora=False)
    _assert_same_parameters(backbone, vit)
    _assert_same_features(backbone, vit)


def test_safetensors_file_loads_exactly(tmp_path):
    from safetensors.torch import save_file

    vit = _source_vit(seed=4)
    save_file({k: v.contiguous() for k, v in vit.state_dict().items()}, str(tmp_path / "model.safetensors"))
    backbone = Backbone(TINY, weights=tmp_path / "model.safetensors", lora=False)
    _assert_same_parameters(backbone, vit)


# --- (c) bad checkpoints --------------------------------------------------------------------------------


def _other_vit(**backbone_overrides) -> DINOv3ViTModel:
    cfg = get_config("tiny", backbone=dataclasses.replace(TINY.backbone, **backbone_overrides))
    return _source_vit(cfg, seed=5)


def _names_a_tensor(message: str, *state_dicts: dict) -> bool:
    return any(key in message for sd in state_dicts for key in sd)


def test_hf_directory_with_other_hidden_size_is_rejected(tmp_path):
    other = _other_vit(hidden_size=64)
    other.save_pretrained(tmp_path / "hf")
    with pytest.raises(ValueError) as err:
        Backbone(TINY, weights=tmp_path / "hf", lora=False)
    assert _names_a_tensor(str(err.value), other.state_dict())
    assert "(1, 1, 64)" in str(err.value)  # the checkpoint's shape is quoted


def test_release_checkpoint_with_other_mlp_width_is_rejected(tmp_path):
    state = _release_state_dict(_other_vit(intermediate_size=128), mask_token_3d=True)
    torch.save(state, tmp_path / RELEASE_NAME)
    with pytest.raises(ValueError, match=r"mlp\.(gate|up|down)_proj\.weight"):
        Backbone(TINY, weights=tmp_path / RELEASE_NAME, lora=False)


def test_release_checkpoint_with_other_hidden_size_is_rejected(tmp_path):
    other = _other_vit(hidden_size=128)
    state = _release_state_dict(other, mask_token_3d=True)
    torch.save(state, tmp_path / RELEASE_NAME)
    with pytest.raises(ValueError) as err:
        Backbone(TINY, weights=tmp_path / RELEASE_NAME, lora=False)
    assert _names_a_tensor(str(err.value), state, other.state_dict())


def test_missing_checkpoint_raises_file_not_found(tmp_path):
    with pytest.raises(FileNotFoundError, match="nowhere.pth"):
        Backbone(TINY, weights=tmp_path / "nowhere.pth", lora=False)
    (tmp_path / "empty_dir").mkdir()
    with pytest.raises(FileNotFoundError, match="config.json"):
        Backbone(TINY, weights=tmp_path / "empty_dir", lora=False)


def test_unknown_key_is_listed(tmp_path):
    state = _release_state_dict(_source_vit(), mask_token_3d=True)
    state["blocks.0.attn.mystery.weight"] = torch.zeros(3)
    torch.save(state, tmp_path / RELEASE_NAME)
    with pytest.raises(ValueError, match=r"blocks\.0\.attn\.mystery\.weight"):
        Backbone(TINY, weights=tmp_path / RELEASE_NAME, lora=False)


def test_release_checkpoint_with_extra_block_is_rejected(tmp_path):
    state = _release_state_dict(_other_vit(num_hidden_layers=5), mask_token_3d=True)
    torch.save(state, tmp_path / RELEASE_NAME)
    with pytest.raises(ValueError, match=r"model\.layer\.4\."):
        Backbone(TINY, weights=tmp_path / RELEASE_NAME, lora=False)


# --- (d) LoRA -------------------------------------------------------------------------------------------


def _lora_backbone() -> Backbone:
    torch.manual_seed(0)
    backbone = Backbone(TINY, lora=True).eval()
    _perturb(backbone.vit, seed=6)
    gen = torch.Generator().manual_seed(7)
    with torch.no_grad():
        for name, p in backbone.vit.named_parameters():
            if "lora_B" in name:
                p.copy_(0.5 * torch.randn(p.shape, generator=gen))
    return backbone


def test_lora_sits_on_attention_projections_with_configured_rank():
    from peft.tuners.lora import LoraLayer

    backbone = _lora_backbone()
    wrapped = {name: m for name, m in backbone.vit.named_modules() if isinstance(m, LoraLayer)}
    expected = {
        f"model.layer.{i}.attention.{target}"
        for i in range(TINY.backbone.num_hidden_layers)
        for target in ("q_proj", "k_proj", "v_proj", "o_proj")
    }
    assert set(wrapped) == expected
    hidden = TINY.backbone.hidden_size
    for layer in wrapped.values():
        assert layer.r["default"] == TINY.lora_rank
        assert layer.lora_A["default"].weight.shape == (TINY.lora_rank, hidden)
        assert layer.lora_B["default"].weight.shape == (hidden, TINY.lora_rank)


def test_only_lora_parameters_are_trainable():
    backbone = _lora_backbone()
    params = dict(backbone.named_parameters())
    trainable = {n for n, p in params.items() if p.requires_grad}
    assert trainable == {n for n in params if "lora_" in n}
    per_layer = 4 * 2 * TINY.lora_rank * TINY.backbone.hidden_size  # q, k, v, o; A and B
    assert sum(params[n].numel() for n in trainable) == TINY.backbone.num_hidden_layers * per_layer


def test_merge_lora_keeps_outputs_and_drops_adapters():
    backbone = _lora_backbone()
    pixels = _pixels()
    with torch.no_grad():
        before = backbone(pixels)
        no_adapter = copy.deepcopy(backbone)
        for name, p in no_adapter.vit.named_parameters():
            if "lora_B" in name:
                p.zero_()
        base_only = no_adapter(pixels)
    # The adapters matter, so "unchanged after merge" below is not trivially true.
    assert max((a - b).abs().max().item() for a, b in zip(before, base_only, strict=True)) > 1e-2

    layer = backbone.vit.model.layer[0].attention.q_proj
    base = layer.get_base_layer().weight.detach().clone()
    scaling = TINY.lora_alpha / TINY.lora_rank
    delta = layer.lora_B["default"].weight @ layer.lora_A["default"].weight * scaling

    backbone.merge_lora()
    assert not backbone.has_lora
    assert not [n for n, _ in backbone.named_parameters() if "lora_" in n]
    assert isinstance(backbone.vit.model.layer[0].attention.q_proj, torch.nn.Linear)
    torch.testing.assert_close(backbone.vit.model.layer[0].attention.q_proj.weight, base + delta.detach())
    with torch.no_grad():
        after = backbone(pixels)
    for a, b in zip(after, before, strict=True):
        torch.testing.assert_close(a, b, atol=1e-5, rtol=0)


def test_merge_lora_without_adapters_is_a_no_op():
    backbone = Backbone(TINY, lora=False)
    state = {k: v.clone() for k, v in backbone.state_dict().items()}
    backbone.merge_lora()
    assert all(torch.equal(v, backbone.state_dict()[k]) for k, v in state.items())


# --- (e) features ---------------------------------------------------------------------------------------


def test_one_feature_map_per_layer_at_canonical_size():
    backbone = Backbone(TINY, lora=True).eval()
    with torch.no_grad():
        feats = backbone(_pixels(batch=3))
    hp, wp = TINY.feature_grid
    assert (hp, wp) == (16, 21)
    assert len(feats) == len(TINY.backbone.feature_layers)
    for f in feats:
        assert f.shape == (3, TINY.backbone.hidden_size, 16, 21)
        assert torch.isfinite(f).all()


def test_paper_backbone_is_vit_s_plus():
    """Table S1 / export notes: ViT-S+/16, about 28.7 M parameters, 341 tokens at 256x336 (meta device)."""
    cfg = get_config("paper")
    with torch.device("meta"):
        vit = DINOv3ViTModel(vit_config(cfg))
    assert sum(p.numel() for p in vit.parameters()) == pytest.approx(28.7e6, rel=0.005)
    c = vit.config
    sizes = (c.hidden_size, c.num_hidden_layers, c.num_attention_heads, c.intermediate_size)
    assert sizes == (384, 12, 6, 1536)
    assert c.use_gated_mlp and c.num_register_tokens == 4 and not c.key_bias
    hp, wp = cfg.feature_grid
    assert 1 + c.num_register_tokens + hp * wp == 341
    assert cfg.backbone.feature_layers == (3, 6, 9, 12)
