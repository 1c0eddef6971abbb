"""Network configurations: ``paper`` (Table S1) and ``tiny`` (same code, small ViT for tests and CPU training).

Every number here is written into the exported model's manifest; the runtime never reads this module.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, replace

from canonnav.runtime.geometry import IN_FRONT_EPS
from canonnav.runtime.sampler import REPRESENTATIONS, TrajectoryNormalization

__all__ = ["BackboneConfig", "ModelConfig", "get_config", "CONFIG_NAMES"]


@dataclass(frozen=True)
class BackboneConfig:
    """DINOv3 ViT hyper-parameters, named as in ``transformers.DINOv3ViTConfig``."""

    hidden_size: int = 384
    num_hidden_layers: int = 12
    num_attention_heads: int = 6
    intermediate_size: int = 1536  # SwiGLU hidden width of ViT-S+ (mlp_ratio 6, 2/3, aligned to 8)
    use_gated_mlp: bool = True
    hidden_act: str = "silu"
    num_register_tokens: int = 4
    patch_size: int = 16
    layerscale_value: float = 1e-5
    rope_theta: float = 100.0
    # 1-based block indices whose outputs are aggregated into f_I (Table S1: 3, 6, 9, 12).
    feature_layers: tuple[int, ...] = (3, 6, 9, 12)

    def __post_init__(self) -> None:
        if self.hidden_size % self.num_attention_heads:
            raise ValueError(f"hidden_size {self.hidden_size} is not divisible by heads {self.num_attention_heads}")
        if (self.hidden_size // self.num_attention_heads) % 4:
            head = self.hidden_size // self.num_attention_heads
            raise ValueError(f"head dim {head} must be a multiple of 4 (2D RoPE)")
        bad = [i for i in self.feature_layers if not 1 <= i <= self.num_hidden_layers]
        if bad or len(self.feature_layers) == 0:
            raise ValueError(f"feature_layers {self.feature_layers!r} outside 1..{self.num_hidden_layers}")


@dataclass(frozen=True)
class ModelConfig:
    """Whole-network configuration. Field groups follow the data path.

    Args:
        name: the configuration's name (``paper``, ``tiny``), written to the manifest.
        canonical_fx, canonical_fy, canonical_cx, canonical_cy: intrinsics of the canonical camera K~ (Eq. 3), px.
        canonical_width, canonical_height: size of the canonical image the encoder takes, px.
        image_mean, image_std: RGB normalization applied inside the encoder graph (DINOv3 / ImageNet statistics).
        canonicalize: False only for the Table 2 "no canonicalization" ablation (resized image, metric goals).
        backbone: the DINOv3 ViT that produces the block outputs f_I is built from.
        lora_rank, lora_alpha, lora_targets: the LoRA adapters fine-tuning the frozen backbone's attention.
        layer_channels: width each selected block's output is projected to (1x1 conv) before they are fused.
        image_channels: C_I, the channels of f_I.
        goal_channels: C_G, the channels of f_G and f_A.
        attention_heads: heads of the goal-to-image cross-attention that gives f_A.
        sor_hidden: hidden width of the Scope-of-Reach head.
        sor_min_std: floor on the SoR head's std (softplus + min_std), so it stays strictly positive.
        unet_channels, unet_kernel, unet_groups: the denoiser's conditional 1D U-Net (NoMaD / Diffusion Policy).
        step_embed_dim: width of the denoiser's diffusion-step embedding.
        trav_hidden, trav_kernel: hidden width and 1D kernel along the path of the traversability head.
        trav_out_of_view: q given to waypoints behind the camera or outside the canonical view.
        trav_min_depth: Eq. 5's in-front test x~ > trav_min_depth in the graph (the runtime's IN_FRONT_EPS).
        trav_ring: radii of rings of extra f_I samples around each waypoint, trajectory units (empty: paper head).
        trav_ring_points: f_I samples per ring.
        trav_context: residual 3x3 convolutions over f_I inside the head, for image context (0: the paper's head).
        num_waypoints: N, waypoints per path.
        num_candidates: B, candidate paths the sampler draws per plan.
        waypoint_spacing_m: arc length between the demonstrations' waypoints, m.
        waypoint_spacing_per_height: when set, waypoints every k camera heights instead (height-invariant in Eq. 4).
        min_camera_height_m: lowest camera the fixed diffusion range covers; sets the fixed trajectory scale.
        trajectory_representation: what the diffusion space holds per waypoint (``runtime.sampler.REPRESENTATIONS``).
        diffusion_center, diffusion_scale: data-fitted diffusion normalization (None: ``normalization()``'s fixed).
        num_diffusion_steps: denoising steps of the DDPM schedule and the sampler.
        beta_schedule: the DDPM noise schedule.
        clip_sample_range: x_0 is clipped to +-clip_sample_range in diffusion space.
        rho_goal_m, rho_disp_m, phi_temp_rad: the goal, displacement and temporal scales of S1.1's path scores.
        lambda_goal, lambda_disp, lambda_temp: the weights of S1.1's goal, displacement and temporal scores.
    """

    name: str = "paper"
    # --- canonical camera (Eq. 3; values of Sec. 3.4 "Implementation details" and Table S2) ---
    canonical_fx: float = 168.0
    canonical_fy: float = 168.0
    canonical_cx: float = 168.0
    canonical_cy: float = 128.0
    canonical_width: int = 336
    canonical_height: int = 256
    # --- image normalization applied inside the encoder graph (DINOv3 / ImageNet statistics) ---
    image_mean: tuple[float, float, float] = (0.485, 0.456, 0.406)
    image_std: tuple[float, float, float] = (0.229, 0.224, 0.225)
    canonicalize: bool = True
    # --- backbone and LoRA ---
    backbone: BackboneConfig = field(default_factory=BackboneConfig)
    lora_rank: int = 3
    lora_alpha: float = 3.0
    lora_targets: tuple[str, ...] = ("q_proj", "k_proj", "v_proj", "o_proj")
    # --- feature aggregation and conditioning (Table S1) ---
    layer_channels: int = 96
    image_channels: int = 256
    goal_channels: int = 256
    attention_heads: int = 8
    # --- Scope-of-Reach head ---
    sor_hidden: int = 256
    sor_min_std: float = 1e-3
    # --- denoiser: conditional 1D U-Net (NoMaD / Diffusion Policy layout) ---
    unet_channels: tuple[int, ...] = (128, 256, 512)
    unet_kernel: int = 5
    unet_groups: int = 8
    step_embed_dim: int = 256
    # --- traversability head ---
    trav_hidden: int = 128
    trav_kernel: int = 3
    trav_out_of_view: float = 0.5
    trav_min_depth: float = IN_FRONT_EPS
    trav_ring: tuple[float, ...] = ()
    trav_ring_points: int = 6
    trav_context: int = 0
    # --- trajectories and diffusion ---
    num_waypoints: int = 16
    num_candidates: int = 30
    waypoint_spacing_m: float = 0.33
    waypoint_spacing_per_height: float | None = None
    min_camera_height_m: float = 0.4
    trajectory_representation: str = "positions"
    diffusion_center: tuple[float, float] | None = None
    diffusion_scale: tuple[float, float] | None = None
    num_diffusion_steps: int = 10
    beta_schedule: str = "squaredcos_cap_v2"
    clip_sample_range: float = 1.0
    # --- path selection (Supplementary S1.1) ---
    rho_goal_m: float = 5.0
    rho_disp_m: float = 5.0
    phi_temp_rad: float = math.pi / 4
    lambda_goal: float = 0.6
    lambda_disp: float = 0.4
    lambda_temp: float = 0.2

    def __post_init__(self) -> None:
        positive = {
            "waypoint_spacing_m": self.waypoint_spacing_m,
            "min_camera_height_m": self.min_camera_height_m,
            "num_waypoints": self.num_waypoints,
            "num_candidates": self.num_candidates,
            "num_diffusion_steps": self.num_diffusion_steps,
        }
        if any(not (isinstance(r, (int, float)) and math.isfinite(r) and r > 0) for r in self.trav_ring):
            raise ValueError(f"trav_ring radii must be finite and > 0, got {self.trav_ring!r}")
        if not (isinstance(self.trav_ring_points, int) and self.trav_ring_points >= 1):
            raise ValueError(f"trav_ring_points must be an integer >= 1, got {self.trav_ring_points!r}")
        for name in ("trav_hidden", "trav_kernel", "trav_context"):
            v, low = getattr(self, name), 0 if name == "trav_context" else 1
            if isinstance(v, bool) or not (isinstance(v, int) and v >= low):
                raise ValueError(f"{name} must be an integer >= {low}, got {v!r}")
        if self.waypoint_spacing_per_height is not None:
            positive["waypoint_spacing_per_height"] = self.waypoint_spacing_per_height
        for key, value in positive.items():
            if not value > 0:
                raise ValueError(f"{key} must be positive, got {value!r}")
        if self.trajectory_representation not in REPRESENTATIONS:
            raise ValueError(f"trajectory_representation must be one of {REPRESENTATIONS}, "
                             f"got {self.trajectory_representation!r}")
        if (self.diffusion_center is None) != (self.diffusion_scale is None):
            raise ValueError("diffusion_center and diffusion_scale are set together or not at all")
        stride = 2 ** (len(self.unet_channels) - 1)
        if self.num_waypoints % stride:
            raise ValueError(f"num_waypoints {self.num_waypoints} must be divisible by the U-Net stride {stride}")
        if self.image_channels % self.attention_heads or self.goal_channels % self.attention_heads:
            raise ValueError(f"attention_heads {self.attention_heads} must divide image and goal channels")
        patch = self.backbone.patch_size
        if self.canonical_width % patch or self.canonical_height % patch:
            raise ValueError(f"canonical size {self.canonical_width}x{self.canonical_height} not a multiple of {patch}")

    def waypoint_spacing(self, height_m: float) -> float:
        """Arc length between the training targets' waypoints (m) for a camera ``height_m`` metres high."""
        if self.waypoint_spacing_per_height is None:
            return self.waypoint_spacing_m
        return self.waypoint_spacing_per_height * float(height_m)

    @property
    def _step(self) -> float:
        """One straight step at the lowest covered camera, in diffusion-space units before scaling."""
        if self.waypoint_spacing_per_height is not None:
            return self.waypoint_spacing_per_height  # height units (metres per metre of height for the twin)
        return self.waypoint_spacing_m / (self.min_camera_height_m if self.canonicalize else 1.0)

    @property
    def _min_height(self) -> float:
        """Lowest camera whose straight path the diffusion range holds (0: every one, spacing per height)."""
        return 0.0 if self.waypoint_spacing_per_height is not None else self.min_camera_height_m

    @property
    def trajectory_scale(self) -> float:
        """Height-normalized units (metres for a no-canonicalization model) per unit of diffusion space."""
        return self.num_waypoints * self._step

    def normalization(self) -> TrajectoryNormalization:
        """The diffusion-space normalization the manifest records and training and the sampler use.

        Without a data fit: positions, center 0, scale ``trajectory_scale`` per axis; increments, center 0,
        scale one step's length (spacing / min height, or spacing metres without canonicalization). With a
        fit, its center and scale; the lowest camera it covers is then the one whose straight-ahead step
        fills the range (spacing / (center_x + clip * scale_x))."""
        if self.diffusion_scale is None:
            scale = self.trajectory_scale if self.trajectory_representation == "positions" else self._step
            return TrajectoryNormalization((0.0, 0.0), (scale, scale), self._min_height,
                                           self.trajectory_representation)
        norm = TrajectoryNormalization(self.diffusion_center, self.diffusion_scale, 0.0,
                                       self.trajectory_representation)
        ahead = norm.forward_reach(self.clip_sample_range, self.num_waypoints) / self.num_waypoints  # per step
        metric = self.canonicalize and self.waypoint_spacing_per_height is None
        low = self.waypoint_spacing_m / ahead if metric and ahead > 0 else 0.0
        return replace(norm, min_camera_height_m=round(low, 4))

    @property
    def feature_grid(self) -> tuple[int, int]:
        """(H_p, W_p) of f_I."""
        p = self.backbone.patch_size
        return self.canonical_height // p, self.canonical_width // p

    @property
    def cond_dim(self) -> int:
        """Width of f_cond = [avgpool(f_I), f_G, f_A] (Eq. 1)."""
        return self.image_channels + 2 * self.goal_channels

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> ModelConfig:
        d = dict(d)
        backbone = BackboneConfig(**_tuples(d.pop("backbone")))
        return cls(backbone=backbone, **_tuples(d))


def _tuples(d: dict) -> dict:
    return {k: tuple(v) if isinstance(v, list) else v for k, v in d.items()}


_TINY_BACKBONE = BackboneConfig(
    hidden_size=96,
    num_hidden_layers=4,
    num_attention_heads=2,
    intermediate_size=192,
    num_register_tokens=4,
    feature_layers=(1, 2, 3, 4),
)

_CONFIGS = {
    "paper": ModelConfig(),
    "tiny": ModelConfig(
        name="tiny",
        backbone=_TINY_BACKBONE,
        lora_rank=2,
        lora_alpha=2.0,
        layer_channels=16,
        image_channels=64,
        goal_channels=64,
        attention_heads=4,
        sor_hidden=64,
        unet_channels=(32, 64, 128),
        step_embed_dim=32,
        trav_hidden=32,
    ),
}
CONFIG_NAMES = tuple(_CONFIGS)


def get_config(name: str, **overrides: object) -> ModelConfig:
    """``paper`` or ``tiny``, optionally with field overrides (e.g. ``waypoint_spacing_m=0.25``)."""
    if name not in _CONFIGS:
        raise ValueError(f"unknown config {name!r}; choose one of {CONFIG_NAMES}")
    return replace(_CONFIGS[name], **overrides)
