"""Server settings: environment variables with the ``CANONNAV_`` prefix, overridden by ``canonnav serve`` flags.

Every field is one environment variable, e.g. ``CANONNAV_MAX_CONCURRENCY=2``; lists are JSON
(``CANONNAV_PROVIDERS='["CUDAExecutionProvider", "CPUExecutionProvider"]'``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Literal

from pydantic import Field, SecretStr, field_validator, model_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

from canonnav.runtime.camera import (
    MAX_ABS_OFFSET_M,
    MAX_ABS_PITCH_DEG,
    MAX_ABS_ROLL_DEG,
    MAX_ABS_YAW_DEG,
    MAX_HEIGHT_M,
    MIN_HEIGHT_M,
    check_distortion,
)

__all__ = ["LOOPBACK_HOSTS", "Settings"]

LOOPBACK_HOSTS = ("127.0.0.1", "localhost", "::1")
"""Host names a request may carry by default (the trusted-host check)."""


class Settings(BaseSettings):
    """Configuration of the HTTP planning service (see docs/server.md for the table)."""

    model_config = SettingsConfigDict(env_prefix="CANONNAV_", extra="ignore", frozen=True)

    # Model and inference.
    model_dir: Path | None = Field(None, description="model directory; unset: the embedded default model")
    providers: list[str] | None = Field(None, description="onnxruntime execution providers, in order of preference; "
                                        "those not available here are dropped with a warning (unless strict)")
    strict_providers: bool = Field(False, description="refuse to start when a listed provider is not available")
    min_view_fraction: float = Field(0.0, ge=0.0, lt=1.0, description="refuse (422, field camera) a plan whose "
                                     "camera saw less of the canonical view than this; 0: never (below the "
                                     "model's view.warn_below_fraction a plan only warns)")
    provider_options: list[dict[str, str]] | None = Field(
        None, description="onnxruntime provider options, one object per provider (JSON list), e.g. OpenVINO's "
                          "device_type and load_config")
    sampler: Literal["auto", "graph", "loop"] = Field(
        "auto", description="the model's fused sampler graph (auto: when it has one) or the per-step loop")
    scheduler: Literal["ddpm", "ddim"] = Field(
        "ddpm", description="ddpm: the model's reverse steps (the paper's sampler); ddim: fewer steps on the same "
                            "weights (steps), a faster mode that changes the plans (GET /v1/model reports it)")
    steps: int | None = Field(None, ge=1, le=1000, description="reverse steps of the ddim scheduler")
    eta: float = Field(0.0, ge=0.0, le=1.0, description="ddim: 0 deterministic from the initial noise, 1 the DDPM "
                                                         "posterior's noise")
    threads: int | None = Field(None, ge=1, description="onnxruntime intra-op threads per session")

    # Binding.
    host: str = Field("127.0.0.1", description="bind address (loopback by default)")
    port: int = Field(8000, ge=0, le=65535, description="TCP port (0: any free port)")
    log_level: Literal["critical", "error", "warning", "info", "debug"] = Field(
        "info", description="uvicorn / canonnav log level")
    access_log: bool = Field(True, description="uvicorn access log, one line per request")

    # Load shedding: K plans run at once, up to max_queue wait behind them, the rest get 503.
    max_concurrency: int = Field(1, ge=1, le=64, description="plans running at once (K)")
    max_queue: int = Field(8, ge=0, le=1024, description="requests waiting for a plan slot")
    retry_after_s: int = Field(1, ge=1, le=3600, description="Retry-After of a 503 when the queue is full")

    # Request limits.
    max_upload_bytes: int = Field(10_000_000, ge=1024, description="largest request body, bytes")
    max_pixels: int = Field(4_194_304, ge=1, description="largest image (width x height), from its header; "
                            "2048 x 2048 by default: 1080p, 2K stereo halves, 2048x1536 fit, 4K frames do not")

    # Connections (uvicorn): bounded, so that half-open or slow clients cannot hold the service.
    max_connections: int = Field(64, ge=1, le=100_000, description="connections past their request head, and "
                                 "tasks; beyond: 503 (connections still waiting for a request head do not count)")
    max_open_connections: int = Field(256, ge=1, le=100_000, description="open connections of every kind, waiting "
                                      "for a request head included; beyond: a new one is closed at once")
    header_timeout_s: float = Field(10.0, gt=0, le=3600, description="request line and headers must arrive "
                                    "within this many seconds of connecting (or of the previous response)")
    body_timeout_s: float = Field(30.0, gt=0, le=3600, description="a request body must arrive within this "
                                  "many seconds of its first read (408 otherwise)")
    shutdown_timeout_s: float = Field(10.0, gt=0, le=3600, description="graceful shutdown: requests in flight get "
                                      "this long to finish; one still receiving its body then gets a 503")
    keep_alive_s: int = Field(5, ge=1, le=3600, description="idle keep-alive connections close after this")

    # Auth: when set, every endpoint but /healthz needs `Authorization: Bearer <token>`.
    api_token: SecretStr | None = Field(None, description="bearer token; unset: no auth, allowed on a loopback "
                                        "address only (see allow_no_token); empty or padded with spaces: refused")
    allow_no_token: bool = Field(False, description="serve a non-loopback address without a token: anyone who can "
                                 "reach it can plan and change NavDP state (logged at start); without this, such "
                                 "a start is refused")
    trusted_hosts: list[str] = Field(list(LOOPBACK_HOSTS), description="Host header names accepted (also the "
                                     "Origin of browser requests): loopback by default, plus the bind address "
                                     "when it is a specific one; '*.example.com' matches subdomains, '*' any")
    expose_model_path: bool = Field(False, description="GET /v1/model includes the model's absolute directory")
    expected_manifest_sha256: str | None = Field(None, pattern="^[0-9a-f]{64}$", description="refuse to start "
                                                 "unless the model's manifest has this sha256 (pinning)")

    # NavDP adapter: camera pose when /navigator_reset does not give one.
    navdp_pitch_deg: float = Field(0.0, gt=-MAX_ABS_PITCH_DEG, lt=MAX_ABS_PITCH_DEG,
                                   description="NavDP camera pitch, degrees down")
    navdp_height_m: float = Field(0.5, ge=MIN_HEIGHT_M, le=MAX_HEIGHT_M,
                                  description="NavDP camera height above ground, m")
    navdp_roll_deg: float = Field(0.0, gt=-MAX_ABS_ROLL_DEG, lt=MAX_ABS_ROLL_DEG,
                                  description="NavDP camera mount roll, degrees (REP-103: right side down positive)")
    navdp_yaw_deg: float = Field(0.0, ge=-MAX_ABS_YAW_DEG, le=MAX_ABS_YAW_DEG,
                                 description="NavDP camera mount yaw, degrees (left positive)")
    navdp_camera_x_m: float = Field(0.0, ge=-MAX_ABS_OFFSET_M, le=MAX_ABS_OFFSET_M,
                                    description="NavDP camera position ahead of the base frame's origin, m")
    navdp_camera_y_m: float = Field(0.0, ge=-MAX_ABS_OFFSET_M, le=MAX_ABS_OFFSET_M,
                                    description="NavDP camera position left of the base frame's origin, m")
    navdp_camera_model: Literal["pinhole", "fisheye"] = Field("pinhole", description="NavDP camera lens model "
                                                              "(pinhole: OpenCV's standard; fisheye: cv2.fisheye)")
    navdp_dist: list[float] | None = Field(None, max_length=14, description="NavDP camera distortion coefficients "
                                           "of navdp_camera_model, a JSON list (unset: none)")
    navdp_max_batch: int = Field(8, ge=1, le=64, description="NavDP frames per step (batch_size); a step takes "
                                 "one admission place and plans its frames one slot at a time")

    @field_validator("api_token")
    @classmethod
    def _token_is_usable(cls, value: SecretStr | None) -> SecretStr | None:
        if value is not None:
            token = value.get_secret_value()
            if not token.strip():
                raise ValueError("is empty or blank: unset it to serve without auth, or set a real token")
            if token != token.strip() or any(c.isspace() for c in token):
                raise ValueError("contains whitespace, which an Authorization header cannot carry: nobody could "
                                 "authenticate")
        return value

    @model_validator(mode="after")
    def _navdp_lens_is_consistent(self) -> Settings:
        try:
            check_distortion(self.navdp_dist, self.navdp_camera_model)
        except ValueError as exc:
            raise ValueError(f"navdp_dist / navdp_camera_model: {exc}") from None
        return self

    @field_validator("trusted_hosts")
    @classmethod
    def _hosts_are_names(cls, value: list[str]) -> list[str]:
        bad = [h for h in value if not h or any(c.isspace() or c in "/@" for c in h)]
        if bad or not value:
            raise ValueError(f"must be a non-empty list of host names (or '*'), got {value!r}")
        return [h.lower() for h in value]
