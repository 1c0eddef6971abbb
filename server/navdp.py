"""NavDP-compatible adapter: the planner-server calls of InternRobotics/NavDP, so CanonNav drops into its
evaluation harness (``utils_tasks/client_utils.py``) unchanged.

    POST /navigator_reset      JSON {intrinsic: 3x3, stop_threshold, batch_size[, pitch_deg, height_m, seed]}
    POST /navigator_reset_env  JSON {env_id}
    POST /pointgoal_step       multipart: image (JPEG, batch_size frames stacked vertically), depth (ignored),
                               goal_data = JSON {"goal_x": [...], "goal_y": [...]}
                               -> {trajectory (B, T, 3), all_trajectory (B, K, T, 3), all_values (B, K)}

Differences from NavDP: RGB only (depth is accepted and ignored), T = the model's 16 waypoints, K = its
30 candidates, values are CanonNav's selection scores (higher is better, not a critic value), and
``stop_threshold`` is stored but not used. Waypoints are (x, y, yaw) in the robot frame with yaw from
consecutive waypoint differences. Each environment's last selected path feeds the temporal-consistency
score of its next step (as-is, or moved by the optional ``odometry`` field); the resets clear it. That state
is the adapter's own (``NavdpState`` on ``app.state.navdp``); the generic ``Service`` knows nothing of NavDP.
Like NavDP's servers, the decoded frame keeps the channel order of the client's array (its clients
encode RGB arrays with ``cv2.imencode``), so no BGR/RGB swap is made here.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Annotated, Any, Literal

import numpy as np
from fastapi import APIRouter, Depends, Form, Request, UploadFile
from pydantic import BaseModel, ConfigDict, Field, TypeAdapter, field_validator
from pydantic.json_schema import SkipJsonSchema

from canonnav.runtime import Camera, Plan, Planner, path_to_current_frame
from canonnav.runtime.camera import (
    DIST_LENGTHS,
    MAX_ABS_OFFSET_M,
    MAX_ABS_PITCH_DEG,
    MAX_ABS_ROLL_DEG,
    MAX_ABS_YAW_DEG,
    MAX_FOCAL_PX,
    MAX_HEIGHT_M,
    MIN_FOCAL_PX,
    MIN_HEIGHT_M,
)

from .errors import ERROR_RESPONSES, ApiError, ErrorResponse, MediaTypeRoute
from .imaging import ImageHeader, check_pixels, check_upload_type, decode_image, read_header, read_upload
from .schemas import (
    MAX_DIST_COEFF,
    MAX_GOAL_M,
    MAX_SEED,
    StrictFinite,
    json_content,
    json_float,
    json_int,
    parse_json_field,
)
from .service import Service, client_gone, get_service, input_error, plan_or_422

__all__ = ["RESET_FIELDS", "STEP_FIELDS", "NavdpSession", "NavdpState", "get_navdp", "router", "with_yaw"]

ALGO = "canonnav"
MAX_BATCH = 64
YAW_EPS_M = 1e-6  # steps shorter than this keep the previous yaw

NAVDP_RESPONSES = {**ERROR_RESPONSES, 409: {"model": ErrorResponse, "description": "no /navigator_reset yet"}}
RESET_FIELDS = {"K": "intrinsic", **{name: "intrinsic" for name in ("fx", "fy", "cx", "cy")},
                "pitch_deg": "pitch_deg", "height_m": "height_m", "roll_deg": "roll_deg", "yaw_deg": "yaw_deg",
                "x_m": "x_m", "y_m": "y_m", "dist": "dist", "camera_model": "camera_model"}
"""``InputError.field`` of ``Camera.from_matrix`` -> the ``/navigator_reset`` field at fault."""
STEP_FIELDS = {"image": "image", "image_size": "image", "goal_xy": "goal_data"}
"""``InputError.field`` of ``Planner.plan`` -> the ``/pointgoal_step`` field at fault (anything else: unplannable)."""

router = APIRouter(route_class=MediaTypeRoute, tags=["navdp"], responses=NAVDP_RESPONSES)
ServiceDep = Annotated[Service, Depends(get_service)]
Focal = json_float(ge=MIN_FOCAL_PX, le=MAX_FOCAL_PX)
Principal = json_float(ge=0, le=MAX_FOCAL_PX)
Zero = json_float(ge=0, le=0)
One = json_float(ge=1, le=1)
Pitch = json_float(gt=-MAX_ABS_PITCH_DEG, lt=MAX_ABS_PITCH_DEG)
Roll = json_float(gt=-MAX_ABS_ROLL_DEG, lt=MAX_ABS_ROLL_DEG)
Yaw = json_float(ge=-MAX_ABS_YAW_DEG, le=MAX_ABS_YAW_DEG)
Offset = json_float(ge=-MAX_ABS_OFFSET_M, le=MAX_ABS_OFFSET_M)
Height = json_float(ge=MIN_HEIGHT_M, le=MAX_HEIGHT_M)
Seed = json_int(ge=0, le=MAX_SEED)
Bounded = Annotated[StrictFinite, Field(ge=-MAX_GOAL_M, le=MAX_GOAL_M)]
Batch = Annotated[list[Bounded], Field(max_length=MAX_BATCH)]
Coefficient = Annotated[StrictFinite, Field(ge=-MAX_DIST_COEFF, le=MAX_DIST_COEFF)]
Coefficients = (Annotated[list[Coefficient], Field(min_length=4, max_length=4)]
                | Annotated[list[Coefficient], Field(min_length=5, max_length=5)]
                | Annotated[list[Coefficient], Field(min_length=8, max_length=8)]
                | Annotated[list[Coefficient], Field(min_length=12, max_length=12)]
                | Annotated[list[Coefficient], Field(min_length=14, max_length=14)])
"""OpenCV's vector lengths (4, 5, 8, 12 or 14) in the schema itself, so a schema-valid body is a plannable one."""
FISHEYE_NEEDS_FOUR = {"allOf": [{
    "if": {"properties": {"camera_model": {"const": "fisheye"}}, "required": ["camera_model"]},
    "then": {"required": ["dist"], "properties": {"dist": {"type": "array", "minItems": 4, "maxItems": 4}}}}]}
"""The lens model's rule in the schema: a body naming the fisheye model gives its 4 coefficients."""


class NavdpReset(BaseModel):
    """``/navigator_reset`` body; unknown keys are ignored, as NavDP's servers do. JSON types are strict (a
    seed is a number, not a string of one; 28.0 is the integer 28, as in JSON Schema)."""

    model_config = ConfigDict(extra="ignore", json_schema_extra=FISHEYE_NEEDS_FOUR)

    intrinsic: tuple[tuple[Focal, Zero, Principal], tuple[Zero, Focal, Principal], tuple[Zero, Zero, One]] = Field(
        description="3x3 pinhole matrix [[fx, 0, cx], [0, fy, cy], [0, 0, 1]] of ONE stacked frame, pixels "
                    f"(fx, fy in [{MIN_FOCAL_PX:g}, {MAX_FOCAL_PX:g}]; the frames must fit it: see /v1/plan's cx)")
    stop_threshold: json_float() = Field(-0.5, description="accepted and stored; CanonNav does not use it")
    batch_size: json_int(ge=1, le=MAX_BATCH) = Field(1, description="frames stacked vertically per step")
    pitch_deg: Pitch | None = Field(None,
                                     description="camera pitch, degrees down (default CANONNAV_NAVDP_PITCH_DEG)")
    height_m: Height | None = Field(None,
                                    description="camera height, m (default CANONNAV_NAVDP_HEIGHT_M)")
    roll_deg: Roll | None = Field(None, description="camera mount roll, degrees, REP-103 right side down positive "
                                                    "(default CANONNAV_NAVDP_ROLL_DEG)")
    yaw_deg: Yaw | None = Field(None, description="camera mount yaw, degrees, left positive "
                                                  "(default CANONNAV_NAVDP_YAW_DEG)")
    x_m: Offset | None = Field(None, description="camera position ahead of the base frame's origin, m (default "
                                                 "CANONNAV_NAVDP_CAMERA_X_M); goals and trajectories stay in the base "
                                                 "frame")
    y_m: Offset | None = Field(None, description="camera position left of the base frame's origin, m (default "
                                                 "CANONNAV_NAVDP_CAMERA_Y_M)")
    camera_model: Literal["pinhole", "fisheye"] | None = Field(
        None, description="lens model of dist: pinhole or fisheye (cv2.fisheye) (default CANONNAV_NAVDP_CAMERA_MODEL)")
    dist: Coefficients | None = Field(None, description="distortion coefficients of camera_model: OpenCV's (4, 5, 8, "
                                                        "12 or 14) or a fisheye's [k1, k2, k3, k4] (default "
                                                        "CANONNAV_NAVDP_DIST, JSON; unset: none)")
    seed: Seed | None = Field(None, description="seeds the sampler noise of the episode")

    @field_validator("dist", mode="before")
    @classmethod
    def _dist_length(cls, value: Any) -> Any:
        """The allowed lengths in one message (the union's own would name its last member's: "at most 4")."""
        if isinstance(value, list) and len(value) not in DIST_LENGTHS:
            raise ValueError(f"dist must have 4, 5, 8, 12 or 14 coefficients (OpenCV's lengths; a fisheye's 4), "
                             f"got {len(value)}")
        return value


class NavdpResetEnv(BaseModel):
    """``/navigator_reset_env`` body."""

    model_config = ConfigDict(extra="ignore")

    env_id: json_int(ge=0, lt=MAX_BATCH) = Field(description="environment (batch entry) to reset")


class NavdpStepForm(BaseModel):
    """``/pointgoal_step`` multipart form (``depth_time``, ``rgb_time`` and other extra fields are ignored)."""

    model_config = ConfigDict(extra="ignore")

    image: UploadFile = Field(description="JPEG (or PNG): batch_size frames stacked vertically")
    depth: UploadFile | str | SkipJsonSchema[None] = Field(
        None, description="16-bit PNG depth (a file or a plain part); accepted and ignored (RGB only)")
    goal_data: str = Field(min_length=2, max_length=65536, description='JSON {"goal_x": [...], "goal_y": [...]}, m, '
                                                                       "robot frame, one entry per frame",
                           json_schema_extra=lambda schema: schema.update(json_content(GOALS)))  # defined below
    odometry: str | SkipJsonSchema[None] = Field(None, max_length=65536,
                                 json_schema_extra=lambda schema: schema.update(json_content(ODOMETRY)),
                                 description='extension: JSON {"dx": [...], "dy": [...], "dyaw": [...]}, each '
                                             "robot's pose in its previous step's frame (m, rad)")


class GoalData(BaseModel):
    goal_x: Batch
    goal_y: Batch


class Odometry(BaseModel):
    dx: Batch
    dy: Batch
    dyaw: Batch


GOALS, ODOMETRY = TypeAdapter(GoalData), TypeAdapter(Odometry)


class NavdpAlgo(BaseModel):
    algo: str = ALGO


class NavdpStepResponse(BaseModel):
    """Trajectories as (x, y, yaw): metres and radians in each robot's frame."""

    trajectory: list[list[list[float]]] = Field(description="(B, T, 3) selected trajectory per frame")
    all_trajectory: list[list[list[list[float]]]] = Field(description="(B, K, T, 3) all candidates")
    all_values: list[list[float]] = Field(description="(B, K) selection scores (higher is better)")


@dataclass
class NavdpSession:
    """One ``/navigator_reset``: the camera of every frame, the batch, each environment's last path."""

    camera: Camera
    batch_size: int
    stop_threshold: float
    rng: np.random.Generator | None
    previous: list[np.ndarray | None] = field(default_factory=list)
    epochs: list[int] = field(default_factory=list)  # bumped by reset_env: a step in flight must not write back

    def __post_init__(self) -> None:
        self.previous = [None] * self.batch_size
        self.epochs = [0] * self.batch_size


@dataclass
class NavdpState:
    """The adapter's server state, one per app (``app.state.navdp``, built in the lifespan): the episode of
    the last ``/navigator_reset``, or None before the first."""

    session: NavdpSession | None = None


def get_navdp(request: Request) -> NavdpState:
    """FastAPI dependency: the app's NavdpState (503 while the lifespan has not built it)."""
    state = getattr(request.app.state, "navdp", None)
    if state is None:
        raise ApiError(503, "not_ready", "the planner is not loaded yet", headers={"Retry-After": "1"})
    return state


NavdpDep = Annotated[NavdpState, Depends(get_navdp)]


def with_yaw(paths: np.ndarray) -> np.ndarray:
    """(..., T, 2) waypoints -> (..., T, 3) with yaw = atan2 of the step from the previous waypoint
    (the first from the origin); a step shorter than YAW_EPS_M keeps the previous yaw (0 at the start)."""
    steps = np.diff(paths, axis=-2, prepend=np.zeros_like(paths[..., :1, :]))
    raw = np.arctan2(steps[..., 1], steps[..., 0])
    moving = np.hypot(steps[..., 0], steps[..., 1]) > YAW_EPS_M
    yaw = np.zeros(raw.shape)
    for t in range(raw.shape[-1]):
        yaw[..., t] = np.where(moving[..., t], raw[..., t], yaw[..., t - 1] if t else 0.0)
    return np.concatenate([paths, yaw[..., None]], axis=-1)


def camera_from_intrinsic(body: NavdpReset, pitch_deg: float, height_m: float, roll_deg: float = 0.0,
                          yaw_deg: float = 0.0, position: tuple[float, float] = (0.0, 0.0),
                          camera_model: str = "pinhole", dist: list[float] | None = None) -> Camera:
    """The camera of one frame (``Camera.from_matrix``); 422 naming ``intrinsic`` for a matrix with
    skew or a last row other than (0, 0, 1), or the field of any other value the runtime rejects."""
    try:
        return Camera.from_matrix(body.intrinsic, pitch_deg, height_m, roll_deg=roll_deg, yaw_deg=yaw_deg,
                                  x_m=position[0], y_m=position[1], camera_model=camera_model, dist=dist)
    except ValueError as exc:  # InputError names the argument; anything else is unplannable
        raise input_error(exc, RESET_FIELDS) from None


@router.post("/navigator_reset", response_model=NavdpAlgo,
             summary="NavDP: start an episode (camera, batch size); clears every environment's state")
async def navigator_reset(body: NavdpReset, service: ServiceDep, state: NavdpDep) -> NavdpAlgo:
    s = service.settings
    pitch = s.navdp_pitch_deg if body.pitch_deg is None else body.pitch_deg
    height = s.navdp_height_m if body.height_m is None else body.height_m
    roll = s.navdp_roll_deg if body.roll_deg is None else body.roll_deg
    yaw = s.navdp_yaw_deg if body.yaw_deg is None else body.yaw_deg
    position = (s.navdp_camera_x_m if body.x_m is None else body.x_m,
                s.navdp_camera_y_m if body.y_m is None else body.y_m)
    if body.batch_size > s.navdp_max_batch:  # a step plans every frame: the work of one request is bounded
        raise ApiError(422, "invalid_field", f"batch_size {body.batch_size}: a step plans every frame, and this "
                       f"service takes at most {s.navdp_max_batch} per step (CANONNAV_NAVDP_MAX_BATCH)", "batch_size")
    model = s.navdp_camera_model if body.camera_model is None else body.camera_model
    # the settings' coefficients belong to the settings' lens model: a body that names a model gives its own
    dist = body.dist if body.dist is not None else s.navdp_dist if body.camera_model is None else None
    camera = camera_from_intrinsic(body, pitch, height, roll, yaw, position, model, dist)
    rng = None if body.seed is None else np.random.default_rng(body.seed)
    state.session = NavdpSession(camera, body.batch_size, body.stop_threshold, rng)
    return NavdpAlgo()


def current_session(state: NavdpState) -> NavdpSession:
    if state.session is None:
        raise ApiError(409, "navdp_not_reset", "call /navigator_reset first")
    return state.session


@router.post("/navigator_reset_env", response_model=NavdpAlgo,
             summary="NavDP: clear one environment's previous path")
async def navigator_reset_env(body: NavdpResetEnv, service: ServiceDep, state: NavdpDep) -> NavdpAlgo:
    session = current_session(state)
    if body.env_id >= session.batch_size:
        raise ApiError(409, "conflict", f"env_id {body.env_id} is outside the current episode's batch of "
                       f"{session.batch_size} (reset with a larger batch_size)", "env_id")
    session.previous[body.env_id] = None
    session.epochs[body.env_id] += 1
    return NavdpAlgo()


def batch_geometry(header: ImageHeader, session: NavdpSession) -> Camera:
    """The per-frame camera for ``batch_size`` frames stacked vertically (422 if the image does not split)."""
    b = session.batch_size
    if header.height % b:
        raise ApiError(422, "invalid_field", f"image: height {header.height} does not split into batch_size "
                       f"{b} frames stacked vertically", "image")
    try:
        return session.camera.with_image_size(header.width, header.height // b)
    except ValueError as exc:
        raise ApiError(422, "invalid_field", f"intrinsic does not fit one {header.width}x{header.height // b} "
                       f"frame: {exc}", "intrinsic") from None


def batch_inputs(form: NavdpStepForm, session: NavdpSession) -> tuple[np.ndarray, list[np.ndarray | None]]:
    """Goals (B, 2) and each environment's previous path in its current frame."""
    goals = parse_json_field(GOALS, "goal_data", form.goal_data)
    b = session.batch_size
    if len(goals.goal_x) != b or len(goals.goal_y) != b:
        raise ApiError(422, "invalid_field", f"goal_data: {len(goals.goal_x)} goal_x and {len(goals.goal_y)} "
                       f"goal_y for batch_size {b}", "goal_data")
    previous = list(session.previous)
    if form.odometry is not None:
        odo = parse_json_field(ODOMETRY, "odometry", form.odometry)
        if not len(odo.dx) == len(odo.dy) == len(odo.dyaw) == b:
            raise ApiError(422, "invalid_field", f"odometry: dx, dy, dyaw need {b} entries each", "odometry")
        previous = [None if p is None else path_to_current_frame(p, odo.dx[i], odo.dy[i], odo.dyaw[i])
                    for i, p in enumerate(previous)]
    return np.stack([goals.goal_x, goals.goal_y], axis=1), previous


def batch_steps(planner: Planner, data: bytes, header: ImageHeader, max_pixels: int, camera: Camera,
                goals: np.ndarray, previous: list[np.ndarray | None], seeds: list[int | None]
                ) -> tuple[list[Callable[[], Plan]], dict[str, Any]]:
    """One worker-thread step per frame of the stacked image (the limiter gives the slot back between them): the
    first decodes the image, each plans its frame. Returns the steps and a dict that gets ``decode_s``."""
    shared: dict[str, Any] = {}
    h = camera.image_size[1]  # type: ignore[index]

    def step(i: int) -> Plan:
        if i == 0:
            start = time.perf_counter()
            shared["stacked"] = decode_image(data, header, max_pixels, "image", to_rgb=False)
            shared["decode_s"] = time.perf_counter() - start
        return plan_or_422(planner, STEP_FIELDS, shared["stacked"][i * h:(i + 1) * h], camera, goals[i],
                           previous_path=previous[i], seed=seeds[i])

    return [lambda i=i: step(i) for i in range(len(goals))], shared


@router.post("/pointgoal_step", response_model=NavdpStepResponse,
             summary="NavDP: plan every environment of the batch toward its point goal")
async def pointgoal_step(form: Annotated[NavdpStepForm, Form(media_type="multipart/form-data")],
                         service: ServiceDep, state: NavdpDep, request: Request) -> dict[str, Any]:
    session = current_session(state)
    s = service.settings
    check_upload_type(form.image, "image")
    data = await read_upload(form.image, "image", s.max_upload_bytes)
    header = read_header(data, "image")
    check_pixels(header, s.max_pixels, "image")
    camera = batch_geometry(header, session)
    goals, previous = batch_inputs(form, session)
    epochs = list(session.epochs)
    seeds = [None if session.rng is None else int(session.rng.integers(2**63)) for _ in range(len(goals))]
    steps, shared = batch_steps(service.planner, data, header, s.max_pixels, camera, goals, previous, seeds)
    plans, waited_s = await service.limiter.run_steps(steps, abandoned=client_gone(request))
    decode_s = shared["decode_s"]
    # NavDP's response has no field for it: log only (the view figures of the batch's first plan: one image)
    service.request_warning("POST /pointgoal_step", camera, plans[0] if plans else None)
    for i, plan in enumerate(plans):
        service.metrics.observe_plan(plan.timings_ms, waited_s, decode_s / len(plans))
        if state.session is session and session.epochs[i] == epochs[i]:  # not reset meanwhile
            session.previous[i] = plan.path
    return {"trajectory": np.stack([with_yaw(p.path) for p in plans]).tolist(),
            "all_trajectory": np.stack([with_yaw(p.candidates) for p in plans]).tolist(),
            "all_values": np.stack([p.scores for p in plans]).tolist()}
