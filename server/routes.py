"""Native API routes: ``POST /v1/plan``, ``POST /v1/canonicalize``, ``GET /v1/model``, ``/healthz``, ``/readyz``,
``/metrics``.

A plan request is checked on the event loop in this order, cheapest first: content type, part type,
size, image header (format and pixel count), JSON fields, camera. Only then does it take a plan slot,
and the image is decoded and planned in a worker thread.
"""

from __future__ import annotations

import base64
import time
from typing import Annotated, Any

import cv2
import numpy as np
from fastapi import APIRouter, Depends, Form, Request, Response

from canonnav.runtime import Camera, Plan, Planner
from canonnav.runtime.view import view_warning

from .errors import ERROR_RESPONSES, ApiError, ErrorResponse, MediaTypeRoute
from .imaging import ImageHeader, check_pixels, check_upload_type, decode_image, read_header, read_upload
from .schemas import (
    DIST_ADAPTER,
    PATH_ADAPTER,
    CameraForm,
    CanonicalizeResponse,
    Health,
    ModelSummary,
    PlanForm,
    PlanResponse,
    Ready,
    parse_json_field,
)
from .service import Service, client_gone, get_service, input_error, plan_or_422

__all__ = ["PLAN_FIELDS", "router"]

router = APIRouter(route_class=MediaTypeRoute)
ServiceDep = Annotated[Service, Depends(get_service)]
NOT_READY = {401: ERROR_RESPONSES[401], 503: {"model": ErrorResponse, "description": "the model is not loaded yet"}}
PLAN_FIELDS = {"image": "image", "image_size": "image", "goal_xy": "goal_x", "previous_path": "previous_path",
               "camera": "camera",
               **{name: name for name in ("fx", "fy", "cx", "cy", "pitch_deg", "height_m", "dist", "roll_deg",
                                          "yaw_deg", "x_m", "y_m", "camera_model")}}
"""``InputError.field`` of the runtime -> the ``/v1/plan`` form field at fault (anything else: unplannable)."""


@router.get("/healthz", response_model=Health, tags=["ops"], summary="The process is alive (never needs auth)")
async def healthz() -> Health:
    return Health()


@router.get("/readyz", response_model=Ready, responses=NOT_READY, tags=["ops"],
            summary="The model is loaded and warmed up")
async def readyz(service: ServiceDep) -> Ready:
    return Ready(model=service.planner.manifest.name, trained=service.planner.trained)


@router.get("/v1/model", response_model=ModelSummary, responses=NOT_READY, tags=["model"],
            summary="Manifest summary of the loaded model")
async def model_summary(service: ServiceDep) -> dict[str, Any]:
    p = service.planner
    summary = p.manifest.summary()
    if not service.settings.expose_model_path:  # where the service's files live is nobody's business by default
        summary.pop("directory", None)
    return {**summary, "traversability": dict(p.manifest.traversability), "providers": list(p.providers),
            "provider_options": p.provider_options, "sampler": p.sampler_mode, "scheduler": p.sampler.describe()}


@router.get("/metrics", tags=["ops"], summary="Prometheus metrics (text exposition format)",
            response_class=Response, responses={200: {"content": {"text/plain": {"schema": {"type": "string"}}},
                                                      "description": "Prometheus text format"}})
async def metrics(request: Request) -> Response:
    body, content_type = request.app.state.metrics.render()
    return Response(body, media_type=content_type)


async def refuse_empty_fields(request: Request) -> None:
    """One rule for optional form fields: absent = the default, empty = 422 naming the field (FastAPI would read
    ``roll_deg=`` as absent, a silent default)."""
    form = await request.form()  # parsed once for the route already; Starlette keeps it
    empty = sorted({key for key, value in form.multi_items() if isinstance(value, str) and value == ""})
    if empty:
        raise ApiError(422, "invalid_field", f"{empty[0]}: empty value; leave an optional field out for its "
                                             f"default (empty fields: {', '.join(empty)})", empty[0])


async def read_frame_upload(form: CameraForm, settings: Any) -> tuple[bytes, ImageHeader, list[float] | None]:
    """The checks every frame upload gets on the event loop, cheapest first: content type, size, image header
    (format, pixel count), then the ``dist`` JSON. Returns the bytes, their header and the distortion."""
    check_upload_type(form.image, "image")
    data = await read_upload(form.image, "image", settings.max_upload_bytes)
    header = read_header(data, "image")
    check_pixels(header, settings.max_pixels, "image")
    dist = None if form.dist is None else parse_json_field(DIST_ADAPTER, "dist", form.dist)
    return data, header, dist


def camera_from_form(form: CameraForm, dist: list[float] | None, header: ImageHeader) -> Camera:
    """The request's Camera, validated against the image size from its header (422 naming the field)."""
    try:
        return Camera(form.fx, form.fy, form.cx, form.cy, form.pitch_deg, form.height_m, dist=dist,
                      roll_deg=form.roll_deg, yaw_deg=form.yaw_deg, x_m=form.x_m, y_m=form.y_m,
                      camera_model=form.camera_model, image_size=(header.width, header.height))
    except ValueError as exc:
        raise input_error(exc, PLAN_FIELDS) from None


def decode_and_plan(planner: Planner, data: bytes, header: ImageHeader, max_pixels: int, camera: Camera,
                    goal: tuple[float, float], previous: np.ndarray | None, seed: int | None
                    ) -> tuple[Plan, float]:
    """Worker thread: decode the image, plan; returns the plan and the decode time in seconds."""
    start = time.perf_counter()
    image = decode_image(data, header, max_pixels)
    decoded = time.perf_counter()
    plan = plan_or_422(planner, PLAN_FIELDS, image, camera, goal, previous_path=previous, seed=seed)
    return plan, decoded - start


@router.post("/v1/plan", response_model=PlanResponse, responses=ERROR_RESPONSES, tags=["plan"],
             summary="Plan a trajectory toward a goal from one RGB image")
async def plan(form: Annotated[PlanForm, Form(media_type="multipart/form-data")],
               service: ServiceDep, request: Request) -> dict[str, Any]:
    settings = service.settings
    await refuse_empty_fields(request)
    data, header, dist = await read_frame_upload(form, settings)
    previous = None if form.previous_path is None else np.asarray(
        parse_json_field(PATH_ADAPTER, "previous_path", form.previous_path), dtype=np.float64)
    camera = camera_from_form(form, dist, header)
    (result, decode_s), waited_s = await service.limiter.run(
        decode_and_plan, service.planner, data, header, settings.max_pixels, camera,
        (form.goal_x, form.goal_y), previous, form.seed, abandoned=client_gone(request))
    service.metrics.observe_plan(result.timings_ms, waited_s, decode_s)
    out = result.to_dict(include_candidates=form.include_candidates)
    out.update(model=service.model_block(), warning=service.request_warning("POST /v1/plan", camera, result),
               server_timings_ms={"queue_wait": round(waited_s * 1e3, 3), "decode": round(decode_s * 1e3, 3)})
    return out


def png_base64(image: np.ndarray) -> str:
    """(H, W, 3) RGB or (H, W) grey uint8 -> base64 of its PNG."""
    bgr = cv2.cvtColor(image, cv2.COLOR_RGB2BGR) if image.ndim == 3 else image
    ok, png = cv2.imencode(".png", bgr)
    if not ok:  # never for uint8 arrays; a server fault, not the client's
        raise RuntimeError("cv2.imencode could not write a PNG")
    return base64.b64encode(png.tobytes()).decode("ascii")


def decode_and_canonicalize(planner: Planner, data: bytes, header: ImageHeader, max_pixels: int,
                            camera: Camera) -> dict[str, Any]:
    """Worker thread: decode, Eq. 3 warp (``Planner.canonicalize``), PNG-encode; the response's image fields."""
    start = time.perf_counter()
    image = decode_image(data, header, max_pixels)
    decoded = time.perf_counter()
    try:
        canon, valid = planner.canonicalize(image, camera)  # (H~, W~, 3) uint8, (H~, W~) bool
    except ValueError as exc:
        raise input_error(exc, PLAN_FIELDS) from None
    except cv2.error as exc:
        raise ApiError(422, "unplannable", f"OpenCV rejected the camera or image: {exc.msg}") from None
    warped = time.perf_counter()
    out = {"image_png": png_base64(canon), "valid_png": png_base64(valid.astype(np.uint8) * 255),
           "valid_fraction": float(valid.mean()), "lens_fold_deg": planner.lens_fold(image, camera)}
    ms = {"decode": decoded - start, "canonicalize": warped - decoded, "encode": time.perf_counter() - warped}
    return {**out, "timings_ms": {k: round(v * 1e3, 3) for k, v in ms.items()}}


@router.post("/v1/canonicalize", response_model=CanonicalizeResponse, responses=ERROR_RESPONSES, tags=["plan"],
             summary="The canonical view of one image (Eq. 3) and its validity mask, without planning")
async def canonicalize(form: Annotated[CameraForm, Form(media_type="multipart/form-data")],
                       service: ServiceDep, request: Request) -> dict[str, Any]:
    """What the network sees: the image warped into the model's canonical camera (level, undistorted pinhole
    K~ from the manifest). With the right camera the level horizon lies on row ``horizon_row`` (c~y) and the
    ground of a point (x, y) metres ahead on Eq. 5's pixel. Checked like ``/v1/plan`` and run in a plan slot."""
    settings = service.settings
    await refuse_empty_fields(request)
    data, header, dist = await read_frame_upload(form, settings)
    camera = camera_from_form(form, dist, header)
    p = service.planner
    out, waited_s = await service.limiter.run(decode_and_canonicalize, p, data, header, settings.max_pixels,
                                              camera, abandoned=client_gone(request))
    out["timings_ms"] = {"queue_wait": round(waited_s * 1e3, 3), **out["timings_ms"]}
    c = p.canonical
    out.update(canonical_camera={"fx": c.fx, "fy": c.fy, "cx": c.cx, "cy": c.cy, "width": c.width,
                                 "height": c.height},
               canonicalize=p.canonicalizes, horizon_row=c.cy if p.canonicalizes else None,
               model=service.model_block(),
               warning=_join(service.request_warning("POST /v1/canonicalize", camera),
                             view_warning(out["valid_fraction"], True, p.view_warn_below,
                                          out.pop("lens_fold_deg"))))
    return out


def _join(*parts: str | None) -> str | None:
    return "; ".join(p for p in parts if p) or None
