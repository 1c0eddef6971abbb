"""Server settings: environment variables with the ``CANONNAV_`` prefix, overridden by ``canonnav serve`` flags.

Every field is one environment variable, e.g. ``CANONNAV_MAX_CONCURRENCY=2``; lists are JSON
(``CANONNAV_PROVIDERS='["CUDAExecutionProvider", "CPUExecutionProvider"]'``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Literal

from pydantic import Field, SecretStr
from pydantic_settings import BaseSettings, SettingsConfigDict

from canonnav.runtime.camera import MAX_ABS_PITCH_DEG, MAX_HEIGHT_M, MIN_HEIGHT_M

__all__ = ["Settings"]


class Settings(BaseSettings):
    """Configuration of the HTTP planning service (see docs/server.md for the table)."""

    model_config = SettingsConfigDict(env_prefix="CANONNAV_", extra="ignore", frozen=True)

    # Model and inference.
    model_dir: Path | None = Field(None, description="model directory; unset: the embedded default model")
    providers: list[str] | None = Field(None, description="onnxruntime execution providers, in order")
    provider_options: list[dict[str, str]] | None = Field(
        None, description="onnxruntime provider options, one object per provider (JSON list), e.g. OpenVINO's "
                          "device_type and load_config")
    sampler: Literal["auto", "graph", "loop"] = Field(
        "auto", description="the model's fused sampler graph (auto: when it has one) or the per-step loop")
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
    max_pixels: int = Field(25_000_000, ge=1, description="largest image (width x height), from its header")

    # Auth: when set, every endpoint but /healthz needs `Authorization: Bearer <token>`.
    api_token: SecretStr | None = Field(None, description="bearer token; unset: no auth")

    # NavDP adapter: camera pose when /navigator_reset does not give one.
    navdp_pitch_deg: float = Field(0.0, gt=-MAX_ABS_PITCH_DEG, lt=MAX_ABS_PITCH_DEG,
                                   description="NavDP camera pitch, degrees down")
    navdp_height_m: float = Field(0.5, ge=MIN_HEIGHT_M, le=MAX_HEIGHT_M,
                                  description="NavDP camera height above ground, m")
