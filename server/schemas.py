"""Pydantic request/response models of the native API; they are the contract ``/openapi.json`` documents.

Units: pixels for intrinsics, degrees (positive = tilted down) for pitch, metres in the robot frame
(x forward, y left) for height, goal and paths.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from fastapi import UploadFile
from pydantic import BaseModel, BeforeValidator, ConfigDict, Field, TypeAdapter, ValidationError
from pydantic.json_schema import SkipJsonSchema

from canonnav.runtime.camera import (
    MAX_ABS_OFFSET_M,
    MAX_ABS_PITCH_DEG,
    MAX_ABS_ROLL_DEG,
    MAX_ABS_YAW_DEG,
    MAX_FOCAL_PX,
    MAX_HEIGHT_M,
    MAX_PRINCIPAL_OFFSET,
    MIN_FOCAL_PX,
    MIN_HEIGHT_M,
)

from .errors import ApiError

__all__ = ["DIST_ADAPTER", "PATH_ADAPTER", "CameraForm", "CanonicalizeResponse", "Health", "ModelBlock",
           "ModelSummary", "PlanForm", "PlanResponse", "Ready", "json_float", "json_int", "parse_json_field"]

MAX_PIXELS_COORD = MAX_FOCAL_PX  # cx, cy bound (pixels) before the image size is known
MAX_SEED = 2**53 - 1  # JSON's largest exact integer: a bigger bound reads as a float and admits larger seeds
MAX_GOAL_M = 1000.0  # |goal_x|, |goal_y| bound (metres)
MAX_DIST_COEFF = 1e3
MAX_PATH_M = 1e4

def _true_or_false(value: Any) -> Any:
    """A form field's boolean as the schema documents it: ``true`` or ``false`` (not 0/1/yes/on)."""
    if isinstance(value, str):
        if value not in ("true", "false"):
            raise ValueError(f"must be true or false, got {value[:20]!r}")
        return value == "true"
    return value


def _json_number(value: Any) -> Any:
    """A JSON body's number as JSON Schema means it: not a string of digits, not a boolean (28.0 is an integer)."""
    if isinstance(value, str | bytes | bool):
        raise ValueError(f"must be a JSON number, got {type(value).__name__} {str(value)[:20]!r}")
    return value


Finite = Annotated[float, Field(allow_inf_nan=False)]


def json_float(**bounds: float) -> Any:
    """A finite JSON number with ``bounds`` (ge, le, gt, lt), as ``Annotated`` (bounds before the type check, so
    that the schema shows them as minimum / maximum)."""
    return Annotated[float, Field(allow_inf_nan=False, **bounds), BeforeValidator(_json_number)]


def json_int(**bounds: int) -> Any:
    """A JSON integer (28.0 included, "28" and true not) with ``bounds``, as ``Annotated``."""
    return Annotated[int, Field(**bounds), BeforeValidator(_json_number)]
StrictFormBool = Annotated[bool, BeforeValidator(_true_or_false), Field(strict=False)]
StrictFinite = Annotated[float, Field(strict=True, allow_inf_nan=False)]
DIST_ADAPTER = TypeAdapter(list[Annotated[StrictFinite, Field(ge=-MAX_DIST_COEFF, le=MAX_DIST_COEFF)]])
PATH_ADAPTER = TypeAdapter(list[tuple[Annotated[StrictFinite, Field(ge=-MAX_PATH_M, le=MAX_PATH_M)],
                                      Annotated[StrictFinite, Field(ge=-MAX_PATH_M, le=MAX_PATH_M)]]])


def json_content(adapter: TypeAdapter[Any]) -> dict[str, Any]:
    """OpenAPI 3.1 for a string that holds JSON: ``contentMediaType`` and the ``contentSchema`` it must match."""
    return {"contentMediaType": "application/json", "contentSchema": adapter.json_schema()}


def parse_json_field(adapter: TypeAdapter[Any], name: str, text: str) -> Any:
    """Validate a form field holding JSON; 422 naming the field (and the element) when it is malformed."""
    try:
        return adapter.validate_json(text)
    except ValidationError as exc:
        err = exc.errors()[0]
        where = ".".join(str(p) for p in (name, *err.get("loc", ())))
        raise ApiError(422, "invalid_field", f"{where}: {err.get('msg')} (got {text[:80]!r})", name) from None


class CameraForm(BaseModel):
    """The multipart form of one image and its camera (``POST /v1/canonicalize``; ``/v1/plan`` adds a goal). A
    form has no null: an optional field is left out (its schema is not nullable)."""

    model_config = ConfigDict(extra="ignore")

    image: UploadFile = Field(description="the RGB image, PNG or JPEG (size and pixel limits apply)")
    fx: Finite = Field(ge=MIN_FOCAL_PX, le=MAX_FOCAL_PX, description="focal length x, pixels; with the image "
                       "width it must give a 1-179 deg field of view")
    fy: Finite = Field(ge=MIN_FOCAL_PX, le=MAX_FOCAL_PX, description="focal length y, pixels; with the image "
                       "height it must give a 1-179 deg field of view")
    cx: Finite = Field(ge=0, le=MAX_PIXELS_COORD, description="principal point x, pixels: within "
                       f"{MAX_PRINCIPAL_OFFSET:g} x width of the image centre")
    cy: Finite = Field(ge=0, le=MAX_PIXELS_COORD, description="principal point y, pixels: within "
                       f"{MAX_PRINCIPAL_OFFSET:g} x height of the image centre")
    pitch_deg: Finite = Field(gt=-MAX_ABS_PITCH_DEG, lt=MAX_ABS_PITCH_DEG,
                              description="camera pitch, degrees, positive = tilted down")
    height_m: Finite = Field(ge=MIN_HEIGHT_M, le=MAX_HEIGHT_M, description="camera height above flat ground, m")
    roll_deg: Finite = Field(0.0, gt=-MAX_ABS_ROLL_DEG, lt=MAX_ABS_ROLL_DEG,
                             description="camera mount roll, degrees (REP-103: right side down positive)")
    yaw_deg: Finite = Field(0.0, ge=-MAX_ABS_YAW_DEG, le=MAX_ABS_YAW_DEG,
                            description="camera mount yaw, degrees (REP-103: turned left positive)")
    x_m: Finite = Field(0.0, ge=-MAX_ABS_OFFSET_M, le=MAX_ABS_OFFSET_M,
                        description="camera position ahead of the robot base frame's origin, m (goal and paths "
                                    "stay in the base frame)")
    y_m: Finite = Field(0.0, ge=-MAX_ABS_OFFSET_M, le=MAX_ABS_OFFSET_M,
                        description="camera position left of the robot base frame's origin, m")
    camera_model: Literal["pinhole", "fisheye"] = Field(
        "pinhole", description="lens model of dist: pinhole (OpenCV's standard model) or fisheye (cv2.fisheye, "
                               "Kannala-Brandt)")
    dist: str | SkipJsonSchema[None] = Field(None, max_length=1024, json_schema_extra=json_content(DIST_ADAPTER),
                             description="JSON list of distortion coefficients: OpenCV's (4, 5, 8, 12 or 14) for "
                                         "a pinhole, exactly [k1, k2, k3, k4] for a fisheye")


class PlanForm(CameraForm):
    """``POST /v1/plan`` multipart form: one image and its camera (:class:`CameraForm`), and a goal."""

    goal_x: Finite = Field(ge=-MAX_GOAL_M, le=MAX_GOAL_M, description="goal, m forward (robot frame)")
    goal_y: Finite = Field(ge=-MAX_GOAL_M, le=MAX_GOAL_M, description="goal, m to the left (robot frame)")
    previous_path: str | SkipJsonSchema[None] = Field(None, max_length=16384,
                                                      json_schema_extra=json_content(PATH_ADAPTER),
                                      description="JSON list of [x, y]: last selected path in the current "
                                                  "robot frame, for the temporal-consistency score")
    seed: int | SkipJsonSchema[None] = Field(None, ge=0, le=MAX_SEED, description="sampler seed; unset: fresh noise")
    include_candidates: StrictFormBool = Field(True, description="true or false; false: candidates, traversability, "
                                               "reach_points and scores come back null (the keys stay)")


class ScoreComponents(BaseModel):
    """Selection scores per candidate (Supplementary S1.1): the total and its components, shape (B,)."""

    total: list[float]
    goal: list[float]
    disp: list[float]
    temp: list[float]


class ScopeOfReach(BaseModel):
    """Scope-of-Reach Gaussian, metres, robot frame."""

    mean: list[float] = Field(description="(2,) mean")
    std: list[float] = Field(description="(2,) standard deviation")


class ModelBlock(BaseModel):
    """Which model planned."""

    name: str
    schema_version: int
    manifest_sha256: str
    trained: bool


class PlanResponse(BaseModel):
    """One plan; metric values in the robot frame (x forward, y left, metres)."""

    path: list[list[float]] = Field(description="(N, 2) the selected trajectory")
    selected: int = Field(description="index of the selected candidate")
    score: float = Field(description="total selection score of the selected candidate")
    reach_point: list[float] = Field(description="(2,) expected reach point of the selected candidate")
    scope_of_reach: ScopeOfReach
    goal_beyond_horizon: bool = Field(description="|goal| > rho_goal (Supplementary S1.1): the goal score saturates "
                                                  "before the goal; the plan is a step toward it")
    num_tied: int = Field(ge=1, description="candidates tied at the best score; > 1: chosen by the tie-break "
                                            "(closest expected reach point, then safest, then lowest index)")
    timings_ms: dict[str, float] = Field(description="planner stages: canonicalize, encoder, sor_head, "
                                                     "denoise_0..9 (or denoise_all: fused sampler graph), "
                                                     "traversability, selection, total")
    server_timings_ms: dict[str, float] = Field(description="queue_wait, decode")
    candidates: list[list[list[float]]] | None = Field(None, description="(B, N, 2) all candidates; "
                                                                         "null with include_candidates=false")
    traversability: list[list[float]] | None = Field(None, description="(B, N) q per waypoint; null with "
                                                                       "include_candidates=false")
    reach_points: list[list[float]] | None = Field(None, description="(B, 2) expected reach points; null with "
                                                                     "include_candidates=false")
    scores: ScoreComponents | None = Field(None, description="null with include_candidates=false")
    view_fraction: float = Field(ge=0, le=1, description="the fraction of the canonical view the camera saw")
    goal_in_view: bool = Field(description="the goal's bearing falls where the camera saw (false: behind, beside "
                                           "or past the edge of its view)")
    view_warning: str | None = Field(None, description="why the view is too little to trust: below the model's "
                                                       "view.warn_below_fraction, the goal out of view, or a lens "
                                                       "model that folds back inside the image")
    model: ModelBlock
    warning: str | None = Field(None, description="set when the model is untrained (plans not meaningful), "
                                                  "the camera is mounted below the model's min_camera_height_m "
                                                  "(long trajectories shortened) or view_warning is set; also "
                                                  "logged at WARNING")


class CanonicalCameraInfo(BaseModel):
    """The model's canonical pinhole K~ and image size (manifest ``canonical_camera``), pixels."""

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int


class CanonicalizeResponse(BaseModel):
    """The canonical view of one image (paper Sec. 3.2, Eq. 3): what the network sees."""

    image_png: str = Field(description="base64 PNG, (H~, W~) RGB: the canonical image, black where not valid")
    valid_png: str = Field(description="base64 PNG, (H~, W~) 8-bit grey: 255 where the source camera saw the "
                                       "canonical pixel, 0 elsewhere (behind it, outside its image or lens view)")
    valid_fraction: float = Field(ge=0, le=1, description="share of canonical pixels that are valid")
    canonical_camera: CanonicalCameraInfo
    canonicalize: bool = Field(description="false: a model without canonicalization (ablation): the image is "
                                           "only resized, and the ground geometry below does not apply")
    horizon_row: float | None = Field(description="row v~ of the level horizon in the canonical image, c~y (Eq. 5 "
                                                  "as x -> infinity); null without canonicalization")
    timings_ms: dict[str, float] = Field(description="queue_wait, decode, canonicalize, encode")
    model: ModelBlock
    warning: str | None = Field(None, description="as in /v1/plan: untrained model, camera below the "
                                                  "model's min_camera_height_m, too little of the canonical "
                                                  "view seen, or a lens model that folds back inside the image")


class Health(BaseModel):
    """Liveness."""

    status: str = "ok"


class Ready(BaseModel):
    """Readiness: the model is loaded and warmed up."""

    status: str = "ready"
    model: str
    trained: bool


class ModelSummary(BaseModel):
    """``Manifest.summary()`` of the loaded model plus the execution providers it runs on."""

    model_config = ConfigDict(extra="allow")

    name: str
    config: str
    schema_version: int
    trained: bool
    manifest_sha256: str
    num_waypoints: int
    num_candidates: int
    waypoint_spacing_m: float = Field(description="arc length between the demonstrations' waypoints, m")
    waypoint_spacing_per_height: float | None = Field(
        default=None, description="when set, the model's waypoints lie this many camera heights apart instead "
                                  "(a taller camera plans further)")
    canonical_camera: dict[str, float]
    traversability: dict[str, float] = Field(description="out_of_view_value: the q the model gives waypoints "
                                             "out of the canonical view (\"unknown\"); min_depth")
    graphs: dict[str, dict[str, Any]]
    precision: dict[str, str] = Field(description="per graph: fp32, fp16, int8-dynamic or int8-qdq")
    accuracy_gate: dict[str, Any] = Field(description="the figures a faster mode passed against fp32 (empty: fp32)")
    providers: list[str]
    provider_options: list[dict[str, str]] | None = None
    sampler: str = Field(description="graph: the fused sampler graph; loop: the per-step denoiser loop")
    scheduler: dict[str, Any] = Field(description="what samples the plans: scheduler (ddpm: the model's steps, the "
                                                  "paper's; ddim: fewer, chosen explicitly), steps, eta (ddim) and "
                                                  "the timesteps")
