"""The native API over FastAPI's TestClient: every endpoint, the plan contract, metrics, the OpenAPI schema."""

from __future__ import annotations

import logging
import warnings

import anyio
import cv2
import numpy as np
import pytest
from fastapi.testclient import TestClient
from prometheus_client.parser import text_string_to_metric_families
from pydantic import ValidationError

from canonnav.models import default_model_dir
from canonnav.runtime import Camera, CameraRangeWarning, Planner
from canonnav.runtime.manifest import load_manifest
from canonnav.server.app import create_app
from canonnav.server.settings import Settings

MANIFEST = load_manifest(default_model_dir())
B, N = MANIFEST.num_candidates, MANIFEST.num_waypoints
STAGES = {"canonicalize", "encoder", "sor_head", *(f"denoise_{j}" for j in range(10)), "traversability",
          "selection", "total"}


def post_plan(client: TestClient, image: bytes, form: dict[str, str], name: str = "scene.png",
              content_type: str = "image/png"):
    return client.post("/v1/plan", files={"image": (name, image, content_type)}, data=form)


def test_healthz_readyz_model(client: TestClient) -> None:
    assert client.get("/healthz").json() == {"status": "ok"}
    ready = client.get("/readyz")
    assert ready.status_code == 200
    assert ready.json() == {"status": "ready", "model": MANIFEST.name, "trained": MANIFEST.trained}
    summary = client.get("/v1/model").json()
    assert summary["manifest_sha256"] == MANIFEST.sha256
    assert summary["num_candidates"] == B and summary["num_waypoints"] == N
    assert set(summary["graphs"]) == {"encoder", "sor_head", "denoiser", "traversability", "planner"}
    assert summary["providers"] == ["CPUExecutionProvider"]
    assert summary["scheduler"] == {"scheduler": "ddpm", "steps": 10, "eta": None, "timesteps": list(range(9, -1, -1))}


def test_a_ddim_service_says_so_and_plans(example_png: bytes, example_form: dict[str, str]) -> None:
    """CANONNAV_SCHEDULER=ddim CANONNAV_STEPS=5: the planner runs DDIM and GET /v1/model reports it."""
    from canonnav.server.app import load_planner

    settings = Settings(scheduler="ddim", steps=5)
    planner = load_planner(settings)
    with TestClient(create_app(settings, planner=planner)) as c:
        assert c.get("/v1/model").json()["scheduler"] == {"scheduler": "ddim", "steps": 5, "eta": 0.0,
                                                          "timesteps": [9, 7, 5, 3, 1]}
        response = post_plan(c, example_png, example_form)
    assert response.status_code == 200, response.text
    assert sorted(k for k in response.json()["timings_ms"] if k.startswith("denoise_")) == [
        f"denoise_{j}" for j in range(5)]
    with pytest.raises(ValidationError):
        Settings(eta=2.0)


def asgi_call(client: TestClient, method: str, path: str, headers: dict[str, str] | None = None
              ) -> tuple[int, dict[str, str], bytes]:
    """One request straight to the app (an HTTP client drops a HEAD's body itself): status, headers, body."""
    raw = [(k.lower().encode(), v.encode()) for k, v in {"host": "testserver", **(headers or {})}.items()]
    scope = {"type": "http", "asgi": {"version": "3.0"}, "http_version": "1.1", "method": method, "scheme": "http",
             "path": path, "raw_path": path.encode(), "root_path": "", "query_string": b"", "headers": raw,
             "client": ("127.0.0.1", 50000), "server": ("testserver", 80)}
    sent: list[dict] = []

    async def call() -> None:
        done, requested = anyio.Event(), False

        async def receive() -> dict:  # the empty body, then (a response listening for it) the disconnect
            nonlocal requested
            if not requested:
                requested = True
                return {"type": "http.request", "body": b"", "more_body": False}
            await done.wait()
            return {"type": "http.disconnect"}

        async def send(message: dict) -> None:
            sent.append(message)
            if message["type"] == "http.response.body" and not message.get("more_body", False):
                done.set()

        await client.app(scope, receive, send)

    client.portal.call(call)
    start = next(m for m in sent if m["type"] == "http.response.start")
    body = b"".join(m.get("body", b"") for m in sent if m["type"] == "http.response.body")
    return start["status"], {k.decode(): v.decode() for k, v in start["headers"]}, body


HEAD_PATHS = ["/healthz", "/readyz", "/v1/model", "/metrics", "/ui/", "/ui/app.js", "/favicon.ico", "/openapi.json",
              "/docs"]


@pytest.mark.parametrize("path", HEAD_PATHS)
def test_head_answers_like_get_without_a_body(client: TestClient, path: str) -> None:
    """HEAD wherever GET answers (load-balancer probes, ``curl -I``): same status and headers, no body."""
    status, headers, body = asgi_call(client, "HEAD", path)
    get_status, get_headers, get_body = asgi_call(client, "GET", path)
    assert (status, body) == (200, b"") and get_status == 200 and get_body
    assert set(headers) == set(get_headers) and headers["content-type"] == get_headers["content-type"]
    if path != "/metrics":  # its numbers move between the two requests
        assert headers["content-length"] == get_headers["content-length"] == str(len(get_body))
    r = client.head(path)
    assert r.status_code == 200 and r.content == b""


def test_head_follows_get_elsewhere(client: TestClient) -> None:
    """HEAD is a GET without its body for redirects, errors and refusals as well, and a 405 allows it."""
    status, headers, body = asgi_call(client, "HEAD", "/")
    assert (status, headers["location"], body) == (307, "ui/", b"")
    status, headers, body = asgi_call(client, "HEAD", "/v1/plan")  # POST only: a GET would be 405 too
    assert (status, headers["allow"], body) == (405, "POST", b"")
    assert asgi_call(client, "HEAD", "/v2/plan")[::2] == (404, b"")
    assert asgi_call(client, "HEAD", "/healthz", {"host": "evil.example"})[::2] == (400, b"")
    r = client.post("/healthz")
    assert r.status_code == 405 and r.headers["allow"] == "GET, HEAD"
    assert "head" not in client.get("/openapi.json").json()["paths"]["/healthz"]  # the framework's, like OPTIONS


def test_plan_example(client: TestClient, example_png: bytes, example_form: dict[str, str]) -> None:
    r = post_plan(client, example_png, example_form)
    assert r.status_code == 200, r.text
    out = r.json()
    assert np.asarray(out["path"]).shape == (N, 2)
    assert np.asarray(out["candidates"]).shape == (B, N, 2)
    assert np.asarray(out["traversability"]).shape == (B, N)
    assert np.asarray(out["reach_points"]).shape == (B, 2)
    assert set(out["scores"]) == {"total", "goal", "disp", "temp"}
    assert all(len(v) == B for v in out["scores"].values())
    assert out["path"] == out["candidates"][out["selected"]]
    assert out["score"] == out["scores"]["total"][out["selected"]] == max(out["scores"]["total"])
    assert len(out["reach_point"]) == 2 and set(out["scope_of_reach"]) == {"mean", "std"}
    assert set(out["timings_ms"]) == STAGES
    assert set(out["server_timings_ms"]) == {"queue_wait", "decode"}
    assert out["model"] == {"name": MANIFEST.name, "schema_version": MANIFEST.schema_version,
                            "manifest_sha256": MANIFEST.sha256, "trained": MANIFEST.trained}
    assert (out["warning"] is None) if MANIFEST.trained else ("untrained" in out["warning"])


def test_plan_matches_direct_call(client: TestClient, default_planner, example_png: bytes,
                                  example_form: dict[str, str]) -> None:
    """Same image, camera, goal and seed: the HTTP plan is the direct Planner.plan result."""
    out = post_plan(client, example_png, example_form).json()
    rgb = cv2.cvtColor(cv2.imdecode(np.frombuffer(example_png, np.uint8), cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
    f = {k: float(v) for k, v in example_form.items()}
    camera = Camera(f["fx"], f["fy"], f["cx"], f["cy"], f["pitch_deg"], f["height_m"])
    direct = default_planner.plan(rgb, camera, (f["goal_x"], f["goal_y"]), seed=0)
    np.testing.assert_allclose(out["candidates"], direct.candidates, rtol=1e-6, atol=1e-9)
    assert out["selected"] == direct.selected


def test_plan_options(client: TestClient, example_png: bytes, example_form: dict[str, str]) -> None:
    lean = post_plan(client, example_png, {**example_form, "include_candidates": "false"}).json()
    full = post_plan(client, example_png, example_form).json()
    assert set(lean) == set(full)  # the same keys: the candidate arrays come back null, as documented
    assert all(lean[k] is None for k in ("candidates", "traversability", "reach_points", "scores"))
    assert all(full[k] is not None for k in ("candidates", "traversability", "reach_points", "scores"))
    assert lean["path"] == full["path"]  # same seed, same plan
    other = post_plan(client, example_png, {**example_form, "seed": "1"}).json()
    assert other["candidates"] != full["candidates"]
    assert not any(full["scores"]["temp"])  # no previous path: temporal term 0
    previous = str(full["path"])
    follow = post_plan(client, example_png, {**example_form, "previous_path": previous}).json()
    assert any(follow["scores"]["temp"])
    dist = post_plan(client, example_png, {**example_form, "dist": "[-0.1, 0.01, 0, 0, 0]"})
    assert dist.status_code == 200 and dist.json()["candidates"] != full["candidates"]


def test_plan_jpeg_and_octet_stream(client: TestClient, example_png: bytes, example_form: dict[str, str]) -> None:
    bgr = cv2.imdecode(np.frombuffer(example_png, np.uint8), cv2.IMREAD_COLOR)
    jpeg = cv2.imencode(".jpg", bgr)[1].tobytes()
    assert post_plan(client, jpeg, example_form, "scene.jpg", "image/jpeg").status_code == 200
    assert post_plan(client, jpeg, example_form, "blob", "application/octet-stream").status_code == 200


def test_metrics_text_format(client: TestClient, example_png: bytes, example_form: dict[str, str]) -> None:
    post_plan(client, example_png, example_form)
    client.get("/no-such-route")
    r = client.get("/metrics")
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/plain")
    families = {f.name: f for f in text_string_to_metric_families(r.text)}
    requests = {(s.labels["route"], s.labels["status"]): s.value for s in families["canonnav_http_requests"].samples
                if s.name.endswith("_total")}
    assert requests[("/v1/plan", "200")] >= 1 and requests[("other", "404")] >= 1
    stages = {s.labels["stage"] for s in families["canonnav_plan_stage_seconds"].samples}
    assert {"encoder", "denoise", "traversability", "total", "queue_wait", "decode"} <= stages
    for name in ("canonnav_http_requests_in_flight", "canonnav_plans_running", "canonnav_plans_queued",
                 "canonnav_http_request_duration_seconds", "canonnav_model_info"):
        assert name in families, name
    assert families["canonnav_http_requests_in_flight"].samples[0].value == 1  # this request


def test_openapi_documents_the_contract(client: TestClient) -> None:
    schema = client.get("/openapi.json").json()
    assert {"/v1/plan", "/v1/model", "/healthz", "/readyz", "/metrics", "/navigator_reset",
            "/navigator_reset_env", "/pointgoal_step"} <= set(schema["paths"])
    plan = schema["paths"]["/v1/plan"]["post"]
    assert "multipart/form-data" in plan["requestBody"]["content"]
    assert {"200", "413", "415", "422", "503"} <= set(plan["responses"])
    components = schema["components"]["schemas"]
    assert {"path", "candidates", "traversability", "scores", "reach_point", "scope_of_reach", "timings_ms",
            "model"} <= set(components["PlanResponse"]["properties"])
    assert set(components["ErrorResponse"]["properties"]) == {"error", "detail", "field", "fields"}
    form = components["PlanForm"]["properties"]
    assert {"image", "fx", "fy", "cx", "cy", "pitch_deg", "height_m", "goal_x", "goal_y", "dist",
            "previous_path", "seed", "include_candidates"} <= set(form)


def test_warnings_are_logged_per_request_not_printed(metric_planner, example_png: bytes,
                                                     example_form: dict[str, str],
                                                     caplog: pytest.LogCaptureFixture) -> None:
    """A camera below the model's range: every request gets the warning in its response and one WARNING log
    record, and plan()'s CameraRangeWarning never reaches the warnings module's output. (On conftest's metric model:
    metric waypoints, so a lowest camera height; the default's are spaced by camera height and have none.)"""
    default_planner = metric_planner
    manifest = default_planner.manifest
    h_min = manifest.trajectory_normalization.min_camera_height_m
    assert h_min > 0
    low = {**example_form, "height_m": str(h_min / 2)}
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")  # nothing hidden by the once-per-location registry
        with TestClient(create_app(Settings(), planner=default_planner)) as c, \
                caplog.at_level(logging.WARNING, logger="canonnav"):
            responses = [post_plan(c, example_png, low) for _ in range(3)]
            fine = post_plan(c, example_png, example_form)
    assert all(r.status_code == 200 for r in responses)
    assert all(f"below the model's min_camera_height_m {h_min:g}" in r.json()["warning"] for r in responses)
    records = [r for r in caplog.records if "min_camera_height_m" in r.getMessage()]
    assert len(records) == 3 and all(r.levelno == logging.WARNING for r in records)
    assert all(r.getMessage().startswith("POST /v1/plan: ") for r in records)
    assert not [w for w in caught if issubclass(w.category, CameraRangeWarning)], [str(w.message) for w in caught]
    assert fine.json()["warning"] is None if manifest.trained else "untrained" in fine.json()["warning"]


def test_far_goal_says_beyond_horizon(client: TestClient, example_png: bytes, example_form: dict[str, str]) -> None:
    """A goal past the selection's goal scale rho_goal is reported, and the tie count is in the response."""
    far = post_plan(client, example_png, {**example_form, "goal_x": "100", "goal_y": "0"})
    near = post_plan(client, example_png, {**example_form, "goal_x": "2", "goal_y": "0"})
    assert far.status_code == near.status_code == 200, far.text
    assert far.json()["goal_beyond_horizon"] is True and near.json()["goal_beyond_horizon"] is False
    assert far.json()["num_tied"] >= 1 and near.json()["num_tied"] >= 1


def test_the_view_figures_and_their_warning(client: TestClient, example_png: bytes,
                                            example_form: dict[str, str]) -> None:
    body = post_plan(client, example_png, example_form).json()
    assert body["view_fraction"] == pytest.approx(0.63, abs=0.01) and body["goal_in_view"] is True
    assert body["view_warning"] is None and body["warning"] is None
    yawed = post_plan(client, example_png, {**example_form, "yaw_deg": "90"}).json()
    assert yawed["view_fraction"] < 0.05 and yawed["goal_in_view"] is False
    assert "canonical view" in yawed["view_warning"] and yawed["view_warning"] in yawed["warning"]
    canon = client.post("/v1/canonicalize", files={"image": ("s.png", example_png, "image/png")},
                        data={k: v for k, v in {**example_form, "yaw_deg": "90"}.items()
                              if k not in ("goal_x", "goal_y", "seed")}).json()
    assert canon["valid_fraction"] < 0.05 and "canonical view" in canon["warning"]
    folding = {**example_form, "dist": "[-0.28, 0.09, 0.0012, -0.0009, -0.015]"}  # peaks inside the 640x480 frame
    folded = post_plan(client, example_png, folding).json()
    assert "lens calibration folds back 58.3 deg" in folded["view_warning"]
    assert folded["view_warning"] in folded["warning"] and folded["view_fraction"] > 0.5
    canon = client.post("/v1/canonicalize", files={"image": ("s.png", example_png, "image/png")},
                        data={k: v for k, v in folding.items() if k not in ("goal_x", "goal_y", "seed")}).json()
    assert "lens calibration folds back 58.3 deg" in canon["warning"]


def test_a_deployment_refuses_plans_from_too_little_view(default_planner, example_png: bytes,
                                                         example_form: dict[str, str]) -> None:
    strict = Planner(default_planner.manifest, min_view_fraction=0.7)
    with TestClient(create_app(Settings(min_view_fraction=0.7), planner=strict)) as c:
        response = post_plan(c, example_png, example_form)
    assert response.status_code == 422, response.text
    body = response.json()
    assert body["field"] == "camera" and "min_view_fraction 70 %" in body["detail"]


@pytest.mark.parametrize("field", ["roll_deg", "yaw_deg", "x_m", "camera_model", "dist", "previous_path", "seed"])
def test_an_empty_optional_field_is_refused_not_defaulted(client: TestClient, example_png: bytes,
                                                          example_form: dict[str, str], field: str) -> None:
    """One rule: an optional field left out takes its default; sent empty, it is a 422 naming it."""
    response = post_plan(client, example_png, {**example_form, field: ""})
    assert response.status_code == 422, response.text
    assert response.json()["field"] == field and "empty value" in response.json()["detail"]


def test_api_answers_carry_nosniff(client: TestClient, example_png: bytes, example_form: dict[str, str]) -> None:
    for response in (client.get("/healthz"), client.get("/v1/model"), post_plan(client, example_png, example_form),
                     client.get("/no/such/route")):
        assert response.headers["x-content-type-options"] == "nosniff", response.url


def test_navdp_reset_names_the_allowed_dist_lengths(client: TestClient) -> None:
    intrinsic = [[381.4, 0.0, 319.5], [0.0, 381.4, 239.5], [0.0, 0.0, 1.0]]
    response = client.post("/navigator_reset", json={"intrinsic": intrinsic, "dist": [0.1] * 6})
    assert response.status_code == 422, response.text
    assert "4, 5, 8, 12 or 14 coefficients" in response.text and "got 6" in response.text


def test_the_schema_says_which_strings_hold_json(client: TestClient) -> None:
    """dist, previous_path, goal_data and odometry are form strings holding JSON: OpenAPI 3.1's contentMediaType and
    the contentSchema each must match, the adapters the routes validate with."""
    from canonnav.server.schemas import DIST_ADAPTER, PATH_ADAPTER

    schemas = client.get("/openapi.json").json()["components"]["schemas"]
    for form, field, schema in (("PlanForm", "dist", DIST_ADAPTER.json_schema()),
                                ("PlanForm", "previous_path", PATH_ADAPTER.json_schema()),
                                ("NavdpStepForm", "goal_data", None), ("NavdpStepForm", "odometry", None)):
        prop = schemas[form]["properties"][field]
        assert prop["type"] == "string" and prop["contentMediaType"] == "application/json", (form, field)
        assert schema is None or prop["contentSchema"] == schema, (form, field)
