"""DINOv3 ViT backbone (transformers) with LoRA (peft), intermediate features, and official weight loading.

Two local checkpoint formats load into it (nothing is ever fetched from a hub):
- the original Meta release, a torch state dict such as ``dinov3_vits16plus_pretrain_lvd1689m-4057cbaa.pth``
  (keys ``blocks.N.attn.qkv.weight``, ``storage_tokens``, ``blocks.N.mlp.w1`` ...);
- a Hugging Face directory (``config.json`` + ``model.safetensors``), as in ``facebook/dinov3-vits16plus-...``.
"""

from __future__ import annotations

import logging
import re
from pathlib import Path

import torch
from torch import nn
from transformers import DINOv3ViTConfig, DINOv3ViTModel

from .config import ModelConfig

__all__ = ["Backbone", "load_dinov3_weights", "convert_original_state_dict", "vit_config"]

log = logging.getLogger(__name__)

# Original release key -> transformers key; (\d+) is the block index.
_ORIGINAL_KEYS = [
    (r"^cls_token$", "embeddings.cls_token"),
    (r"^mask_token$", "embeddings.mask_token"),
    (r"^storage_tokens$", "embeddings.register_tokens"),
    (r"^patch_embed\.proj\.(weight|bias)$", r"embeddings.patch_embeddings.\1"),
    (r"^blocks\.(\d+)\.norm(1|2)\.(weight|bias)$", r"model.layer.\1.norm\2.\3"),
    (r"^blocks\.(\d+)\.attn\.proj\.(weight|bias)$", r"model.layer.\1.attention.o_proj.\2"),
    (r"^blocks\.(\d+)\.ls(1|2)\.gamma$", r"model.layer.\1.layer_scale\2.lambda1"),
    (r"^blocks\.(\d+)\.mlp\.w1\.(weight|bias)$", r"model.layer.\1.mlp.gate_proj.\2"),  # SwiGLU: silu(w1 x) * w2 x
    (r"^blocks\.(\d+)\.mlp\.w2\.(weight|bias)$", r"model.layer.\1.mlp.up_proj.\2"),
    (r"^blocks\.(\d+)\.mlp\.w3\.(weight|bias)$", r"model.layer.\1.mlp.down_proj.\2"),
    (r"^blocks\.(\d+)\.mlp\.fc1\.(weight|bias)$", r"model.layer.\1.mlp.up_proj.\2"),  # plain MLP variants
    (r"^blocks\.(\d+)\.mlp\.fc2\.(weight|bias)$", r"model.layer.\1.mlp.down_proj.\2"),
    (r"^norm\.(weight|bias)$", r"norm.\1"),
]
_QKV = re.compile(r"^blocks\.(\d+)\.attn\.qkv\.(weight|bias)$")
_IGNORED = re.compile(r"(^rope_embed\.periods$|\.bias_mask$|^local_cls_norm\.|^head\.)")


def vit_config(cfg: ModelConfig) -> DINOv3ViTConfig:
    """transformers config for the backbone of ``cfg`` at the canonical resolution."""
    b = cfg.backbone
    return DINOv3ViTConfig(
        hidden_size=b.hidden_size,
        num_hidden_layers=b.num_hidden_layers,
        num_attention_heads=b.num_attention_heads,
        intermediate_size=b.intermediate_size,
        use_gated_mlp=b.use_gated_mlp,
        hidden_act=b.hidden_act,
        num_register_tokens=b.num_register_tokens,
        patch_size=b.patch_size,
        layerscale_value=b.layerscale_value,
        rope_theta=b.rope_theta,
        image_size=[cfg.canonical_height, cfg.canonical_width],
        key_bias=False,
        # Canonical images have one fixed geometry: no RoPE position jitter/rescaling when fine-tuning.
        pos_embed_rescale=None,
        attn_implementation="sdpa",
    )


def convert_original_state_dict(state: dict[str, torch.Tensor], hidden_size: int) -> dict[str, torch.Tensor]:
    """Rename an original-release DINOv3 state dict to ``DINOv3ViTModel`` keys.

    The fused ``qkv`` (3C, C) is split; the key bias, which the release masks to zero (``bias_mask``), is
    dropped (transformers has ``key_bias=False``). Unknown keys raise instead of being skipped.
    """
    out: dict[str, torch.Tensor] = {}
    unknown = []
    for key, value in state.items():
        if _IGNORED.search(key):
            continue
        m = _QKV.match(key)
        if m:
            block, kind = m.groups()
            if value.shape[0] != 3 * hidden_size:
                raise ValueError(
                    f"{key} is {tuple(value.shape)}, expected first dim 3 x hidden_size = {3 * hidden_size}"
                )
            q, k, v = torch.split(value, hidden_size, dim=0)
            prefix = f"model.layer.{block}.attention"
            out[f"{prefix}.q_proj.{kind}"], out[f"{prefix}.v_proj.{kind}"] = q, v
            if kind == "weight":
                out[f"{prefix}.k_proj.weight"] = k
            continue
        if key == "mask_token" and value.ndim == 2:
            value = value[:, None, :]  # release (1, C) -> transformers (1, 1, C)
        for pattern, repl in _ORIGINAL_KEYS:
            if re.match(pattern, key):
                out[re.sub(pattern, repl, key)] = value
                break
        else:
            unknown.append(key)
    if unknown:
        raise ValueError(f"unrecognised keys in DINOv3 checkpoint: {unknown[:8]}{' ...' if len(unknown) > 8 else ''}")
    return out


def _read_checkpoint(path: Path) -> dict[str, torch.Tensor]:
    if path.is_dir():
        if not (path / "config.json").exists():
            raise FileNotFoundError(f"{path} is a directory without config.json (expected a Hugging Face DINOv3 dir)")
        hf = DINOv3ViTModel.from_pretrained(path, local_files_only=True)
        return hf.state_dict()
    if path.suffix == ".safetensors":
        from safetensors.torch import load_file

        return load_file(str(path))
    state = torch.load(path, map_location="cpu", weights_only=True)
    for nested in ("model", "state_dict", "teacher"):
        if isinstance(state, dict) and nested in state and isinstance(state[nested], dict):
            state = state[nested]
    return state


def load_dinov3_weights(vit: DINOv3ViTModel, path: str | Path) -> None:
    """Load official DINOv3 weights from a local ``.pth`` (original release), ``.safetensors`` or HF dir."""
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"DINOv3 checkpoint not found: {path}")
    state = _read_checkpoint(path)
    if any(k.startswith("blocks.") for k in state):
        state = convert_original_state_dict(state, vit.config.hidden_size)
    own = vit.state_dict()
    mismatched = [k for k in own if k in state and tuple(state[k].shape) != tuple(own[k].shape)]
    if mismatched:
        k = mismatched[0]
        raise ValueError(
            f"checkpoint {path} does not fit this backbone: {k} is {tuple(state[k].shape)}, "
            f"expected {tuple(own[k].shape)} ({len(mismatched)} tensors differ)"
        )
    missing, unexpected = vit.load_state_dict(state, strict=False)
    if missing or unexpected:
        raise ValueError(f"checkpoint {path}: missing keys {missing[:6]}, unexpected keys {unexpected[:6]}")
    log.info("loaded DINOv3 weights from %s (%d tensors)", path, len(state))


class Backbone(nn.Module):
    """DINOv3 ViT returning the patch features after the configured blocks.

    Input ``(B, 3, H, W)`` ImageNet-normalized; output a list of ``(B, C_vit, H/16, W/16)`` maps, one per
    entry of ``feature_layers`` (1-based), each passed through the ViT's final LayerNorm (as DINOv3's
    ``get_intermediate_layers(norm=True)``), class and register tokens dropped.
    """

    def __init__(self, cfg: ModelConfig, weights: str | Path | None = None, lora: bool = True) -> None:
        super().__init__()
        self.cfg = cfg
        vit = DINOv3ViTModel(vit_config(cfg))
        if weights is not None:
            load_dinov3_weights(vit, weights)
        self.vit: nn.Module = vit
        self.has_lora = False
        if lora and cfg.lora_rank > 0:
            self._add_lora()

    def _add_lora(self) -> None:
        from peft import LoraConfig, inject_adapter_in_model

        lora_cfg = LoraConfig(
            r=self.cfg.lora_rank, lora_alpha=self.cfg.lora_alpha, target_modules=list(self.cfg.lora_targets)
        )
        self.vit = inject_adapter_in_model(lora_cfg, self.vit)
        for name, p in self.vit.named_parameters():
            p.requires_grad = "lora_" in name
        self.has_lora = True

    def merge_lora(self) -> None:
        """Fold the LoRA update into the base weights and drop the adapters (done before export)."""
        if not self.has_lora:
            return
        from peft.tuners.lora import LoraLayer

        for parent in list(self.vit.modules()):
            for child_name, child in list(parent.named_children()):
                if isinstance(child, LoraLayer):
                    child.merge()
                    setattr(parent, child_name, child.get_base_layer())
        self.has_lora = False

    def forward(self, pixels: torch.Tensor) -> list[torch.Tensor]:
        vit = self.vit
        b, _, h, w = pixels.shape
        p = self.cfg.backbone.patch_size
        hidden = vit.embeddings(pixels)  # (B, 1 + R + HpWp, C)
        rope = vit.rotary_emb(pixels)
        prefix = 1 + self.cfg.backbone.num_register_tokens
        wanted = set(self.cfg.backbone.feature_layers)
        feats = []
        for index, layer in enumerate(vit.model.layer, start=1):
            hidden = layer(hidden, position_embeddings=rope)
            if index in wanted:
                tokens = vit.norm(hidden)[:, prefix:, :]  # (B, HpWp, C)
                feats.append(tokens.transpose(1, 2).reshape(b, -1, h // p, w // p))
            if index == max(wanted):
                break
        return feats
