"""Hardening (issue 12): bounded cost per request, honest cameras, safe defaults, the contract. Every loop
here is bounded in count and time and only loopback addresses are used."""

from __future__ import annotations

import asyncio
import json
import logging
import re
import socket
import time

import httpx
import numpy as np
import pytest
from fastapi.testclient import TestClient

from canonnav.runtime import Camera, InputError
from canonnav.server.app import create_app
from canonnav.server.settings import Settings

from .test_navdp import INTRINSIC, frames, step_request


@pytest.fixture
def nav(default_planner):
    with TestClient(create_app(Settings(), planner=default_planner)) as c:
        yield c


# --- 7. one set of camera bounds ----------------------------------------------------------------------------


@pytest.mark.parametrize("fx", [5e-324, 1e-300, 0.5, 1e308, 2e6])
def test_runtime_refuses_nonsense_focal_lengths(fx):
    with pytest.raises(InputError, match=r"fx must be in \[1, 1000000\] pixels") as info:
        Camera(fx, 500.0, 320.0, 240.0, 5.0, 0.5)
    assert info.value.field == "fx"


@pytest.mark.parametrize(("kwargs", "field", "match"), [
    ({"fx": 2.0}, "fx", "field of view of 179.3 deg"),  # 2 atan(640 / 4) = 179.3 deg
    ({"fy": 1e5}, "fy", "field of view of 0.275"),
    ({"cx": 319.5, "size": (320, 240)}, "cx", "within 80 px of the image centre 159.5"),  # a 640x480 calibration
    ({"cy": 10.0}, "cy", "within 120 px of the image centre 239.5"),
])
def test_intrinsics_must_fit_the_image(kwargs, field, match):
    size = kwargs.pop("size", (640, 480))
    values = {"fx": 500.0, "fy": 500.0, "cx": 319.5, "cy": 239.5, **kwargs}
    with pytest.raises(InputError, match=match) as info:
        Camera(**values, pitch_deg=5.0, height_m=0.5, image_size=size)
    assert info.value.field == field
    Camera(500.0, 500.0, 319.5, 239.5, 5.0, 0.5, image_size=(640, 480))  # a real camera passes


@pytest.mark.parametrize("fx", ["5e-324", "1e-300", "0.5"])
def test_native_endpoint_refuses_a_tiny_focal_length(client, example_form, example_png, fx):
    r = client.post("/v1/plan", data={**example_form, "fx": fx}, files={"image": ("f.png", example_png, "image/png")})
    assert r.status_code == 422 and r.json()["field"] == "fx", r.text


def test_openapi_schema_carries_the_runtime_bounds(client):
    from canonnav.runtime.camera import MAX_FOCAL_PX, MAX_HEIGHT_M, MIN_FOCAL_PX

    schema = client.get("/openapi.json").json()["components"]["schemas"]
    form = next(v for k, v in schema.items() if k.startswith("Body_plan") or k == "PlanForm")["properties"]
    assert form["fx"]["minimum"] == MIN_FOCAL_PX and form["fx"]["maximum"] == MAX_FOCAL_PX
    assert form["height_m"]["maximum"] == MAX_HEIGHT_M and form["cx"]["minimum"] == 0


@pytest.mark.parametrize("fx", [1e308, 1e-3])
def test_navdp_reset_refuses_nonsense_intrinsics(nav, fx):
    k = INTRINSIC.copy()
    k[0, 0] = fx
    r = nav.post("/navigator_reset", json={"intrinsic": k.tolist(), "stop_threshold": -0.5, "batch_size": 1})
    assert r.status_code == 422 and r.json()["field"] == "intrinsic", r.text


def test_navdp_step_refuses_a_frame_of_another_resolution(nav):
    k = INTRINSIC.copy()
    k[0, 2], k[1, 2] = 319.5, 239.5  # a 640x480 calibration; the frames are 320x240
    r = nav.post("/navigator_reset", json={"intrinsic": k.tolist(), "stop_threshold": -0.5, "batch_size": 1})
    assert r.status_code == 200
    r = nav.post("/pointgoal_step", **step_request(frames(1), np.array([[3.0, 0.0]])))
    assert r.status_code == 422 and r.json()["field"] == "intrinsic" and "another resolution" in r.json()["detail"]




# --- 1. bounded work per request, fair admission: a batch takes one place and the slot one plan at a time --------


def test_navdp_reset_refuses_a_batch_over_the_limit(default_planner):
    with TestClient(create_app(Settings(navdp_max_batch=4), planner=default_planner)) as c:
        body = {"intrinsic": INTRINSIC.tolist(), "stop_threshold": -0.5}
        r = c.post("/navigator_reset", json={**body, "batch_size": 64})
        assert r.status_code == 422 and r.json()["field"] == "batch_size"
        assert "at most 4 per step (CANONNAV_NAVDP_MAX_BATCH)" in r.json()["detail"]
        assert c.post("/navigator_reset", json={**body, "batch_size": 4}).status_code == 200
    with TestClient(create_app(Settings(max_concurrency=1, max_queue=2), planner=default_planner)) as c:
        # a batch of 4 takes one admission place, so it fits 1 slot + 2 queued
        assert c.post("/navigator_reset", json={**body, "batch_size": 4}).status_code == 200


def test_a_batch_takes_one_place_and_gives_the_slot_back_between_its_plans():
    """The rule: one admission place per request; the slot per plan, FIFO. A single plan that arrives while a
    batch of 4 runs is planned after the batch's current plan, not after all four."""
    import threading

    from canonnav.server.concurrency import PlanLimiter
    from canonnav.server.errors import ApiError

    order: list[str] = []
    gate = threading.Event()

    def plan(name: str):
        def run() -> str:
            if name == "batch-0":
                gate.wait(10)  # the batch's first plan holds the slot until the single one has queued
            order.append(name)
            return name
        return run

    async def main() -> None:
        limiter = PlanLimiter(1, 1, 1)  # 2 places: the batch and one more request
        batch = asyncio.ensure_future(limiter.run_steps([plan(f"batch-{i}") for i in range(4)]))
        await asyncio.sleep(0.05)
        single = asyncio.ensure_future(limiter.run(plan("single")))
        await asyncio.sleep(0.05)
        with pytest.raises(ApiError) as info:  # both places taken: a third request is refused
            await limiter.run(plan("third"))
        assert info.value.status == 503 and "no room for this request" in info.value.detail
        gate.set()
        results, _ = await batch
        assert results == [f"batch-{i}" for i in range(4)] and (await single)[0] == "single"
        assert order == ["batch-0", "single", "batch-1", "batch-2", "batch-3"]  # one batch plan, then the single
        assert (limiter.running, limiter.queued, limiter.rejected) == (0, 0, 1)

    asyncio.run(main())


# --- 4. abandoned requests are dropped before they take a plan slot --------------------------------------


def test_an_abandoned_request_is_not_planned(monkeypatch):
    from canonnav.server import concurrency
    from canonnav.server.concurrency import Abandoned, PlanLimiter

    monkeypatch.setattr(concurrency, "ABANDON_CHECK_AFTER_S", 0.0)  # checked even without a wait

    calls = []

    async def main() -> None:
        limiter = PlanLimiter(1, 2, 1)

        async def gone():
            return True

        with pytest.raises(Abandoned) as info:
            await limiter.run(calls.append, "x", abandoned=gone)
        assert info.value.status == 499 and limiter.abandoned == 1 and limiter.queued == 0

    asyncio.run(main())
    assert calls == []


# --- 2. the default pixel limit --------------------------------------------------------------------------


def test_default_pixel_limit_fits_robot_cameras_and_refuses_a_5000_square(client, example_form):
    from .test_errors import png_header

    assert Settings().max_pixels == 2048 * 2048
    r = client.post("/v1/plan", data=example_form, files={"image": ("big.png", png_header(5000, 5000), "image/png")})
    assert r.status_code == 413 and "over the limit of 4194304" in r.json()["detail"]
    for w, h in ((1920, 1080), (2208, 1242), (2048, 1536)):
        assert w * h <= Settings().max_pixels


# --- 8. safe auth defaults -------------------------------------------------------------------------------


@pytest.mark.parametrize(("token", "why"), [("", "empty or blank"), ("   ", "empty or blank"),
                                            (" s3cret", "whitespace"), ("s3 cret", "whitespace")])
def test_unusable_tokens_are_refused(token, why):
    from pydantic import ValidationError

    with pytest.raises(ValidationError, match=why):
        Settings(api_token=token)


def test_serve_refuses_an_empty_token_in_one_line_without_echoing_it(capsys, monkeypatch):
    from canonnav.cli import main

    monkeypatch.setenv("CANONNAV_API_TOKEN", " hunter2 ")
    assert main(["serve", "--port", "0"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("canonnav: error: setting api_token (CANONNAV_API_TOKEN): ") and len(err.splitlines()) == 1
    assert "hunter2" not in err


def test_serving_a_public_address_without_a_token_is_refused_unless_opted_out(monkeypatch, caplog, capsys):
    """TorchServe's rule: exposed on a network the service needs a token; serving without one takes an explicit
    opt-in (CANONNAV_ALLOW_NO_TOKEN / --no-token), logged."""
    from canonnav.server import app as app_module

    bound = []
    monkeypatch.setattr(app_module, "bind_socket",
                        lambda host, port: bound.append(host) or (_ for _ in ()).throw(OSError("stop here")))
    assert app_module.serve(Settings(host="0.0.0.0", port=0)) == 2
    err = capsys.readouterr().err
    assert "needs a token: set CANONNAV_API_TOKEN, or CANONNAV_ALLOW_NO_TOKEN=true" in err and not bound
    with caplog.at_level(logging.WARNING, logger="canonnav.server.app"):
        assert app_module.serve(Settings(host="0.0.0.0", port=0, allow_no_token=True)) == 2  # the bind stub
    assert "serving 0.0.0.0 without a token (CANONNAV_ALLOW_NO_TOKEN)" in caplog.text and bound == ["0.0.0.0"]
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="canonnav.server.app"):
        app_module.serve(Settings(host="127.0.0.1", port=0))
        app_module.serve(Settings(host="0.0.0.0", port=0, api_token="s3cret"))
    assert "without a token" not in caplog.text and bound == ["0.0.0.0", "127.0.0.1", "0.0.0.0"]


# --- 9. trusted hosts and cross-site requests ------------------------------------------------------------


def test_dns_rebinding_and_cross_site_posts_are_refused(default_planner, example_form, example_png):
    with TestClient(create_app(Settings(trusted_hosts=["127.0.0.1", "localhost", "::1"]), planner=default_planner),
                    base_url="http://127.0.0.1:8000") as c:
        assert c.get("/healthz").status_code == 200
        r = c.get("/readyz", headers={"Host": "evil.example"})
        assert r.status_code == 400 and r.json()["error"] == "untrusted_host"
        assert c.get("/readyz", headers={"Host": "[::1]:8000"}).status_code == 200
        for sneaky in ("evil.example@127.0.0.1", "127.0.0.1:8000, evil.example", "127.0.0.1 evil.example",
                       "127.0.0.1:8000@evil.example", "127.0.0.1/evil", "127.0.0.1:99999999"):
            r = c.get("/readyz", headers={"Host": sneaky})
            assert r.status_code == 400 and r.json()["error"] == "untrusted_host", sneaky
        files = {"image": ("a.png", example_png, "image/png")}
        r = c.post("/v1/plan", data=example_form, files=files, headers={"Origin": "https://evil.example"})
        assert r.status_code == 403 and r.json()["error"] == "untrusted_origin"
        r = c.post("/navigator_reset", json={"intrinsic": INTRINSIC.tolist(), "batch_size": 1},
                   headers={"Origin": "null"})
        assert r.status_code == 403
        r = c.post("/v1/plan", data=example_form, files=files, headers={"Origin": "http://localhost:8000"})
        assert r.status_code == 200
    with TestClient(create_app(Settings(host="192.168.1.20", trusted_hosts=["*.robot.lan"]), planner=default_planner),
                    base_url="http://192.168.1.20:8000") as c:  # the bind address is trusted, and the pattern
        assert c.get("/readyz").status_code == 200
        assert c.get("/readyz", headers={"Host": "base.robot.lan"}).status_code == 200
        assert c.get("/readyz", headers={"Host": "robot.lan.evil.example"}).status_code == 400


# --- 10. the model path stays private; 12. manifest pinning ------------------------------------------------


def test_model_summary_hides_the_directory_unless_asked(default_planner):
    with TestClient(create_app(Settings(), planner=default_planner)) as c:
        assert "directory" not in c.get("/v1/model").json()
    with TestClient(create_app(Settings(expose_model_path=True), planner=default_planner)) as c:
        assert c.get("/v1/model").json()["directory"] == str(default_planner.manifest.directory)


def test_pinned_manifest_sha256(default_planner):
    from canonnav.runtime import ModelError
    from canonnav.server.app import load_planner

    sha = default_planner.manifest.sha256
    assert load_planner(Settings(expected_manifest_sha256=sha)).manifest.sha256 == sha
    with pytest.raises(ModelError, match="is not the pinned"):
        load_planner(Settings(expected_manifest_sha256="0" * 64))


# --- 14. providers for a mixed fleet ---------------------------------------------------------------------


def test_unavailable_providers_fall_back_with_a_logged_warning(caplog):
    from canonnav.server.app import load_planner

    with caplog.at_level(logging.WARNING, logger="canonnav.server.app"):
        planner = load_planner(Settings(providers=["CUDAExecutionProvider", "CPUExecutionProvider"]))
    assert planner.providers == ["CPUExecutionProvider"]
    assert "['CUDAExecutionProvider'] are not available here" in caplog.text
    with TestClient(create_app(Settings(), planner=planner)) as c:
        assert c.get("/v1/model").json()["providers"] == ["CPUExecutionProvider"]
    with pytest.raises(InputError, match="not available here"):
        load_planner(Settings(providers=["CUDAExecutionProvider"], strict_providers=True))


# --- 3. header and body deadlines, bounded connections (a real uvicorn on loopback) ------------------------


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.slow
def test_half_open_and_trickling_clients_are_cut_off(default_planner):
    """uvicorn in a thread with short deadlines: a connection that sends no head is closed after the header
    timeout, a body trickled slower than the body timeout gets 408, and a healthy request still answers."""
    import threading

    from canonnav.server import app as app_module

    port = _free_port()
    settings = Settings(port=port, header_timeout_s=0.5, body_timeout_s=0.6, access_log=False, log_level="warning")
    app = create_app(settings, planner=default_planner)
    sock = app_module.bind_socket("127.0.0.1", port)
    runner = threading.Thread(target=app_module._run_uvicorn, args=(app, sock), daemon=True)
    runner.start()
    deadline = time.monotonic() + 20
    while time.monotonic() < deadline:
        try:
            if httpx.get(f"http://127.0.0.1:{port}/healthz", timeout=1).status_code == 200:
                break
        except httpx.HTTPError:
            time.sleep(0.05)
    try:
        silent = socket.create_connection(("127.0.0.1", port), timeout=5)
        silent.sendall(b"GET /healthz HTTP/1.1\r\nHost: 127.0.0.1\r\n")  # never ends its headers
        start = time.monotonic()
        assert silent.recv(1024) == b""  # closed by the server...
        assert 0.4 <= time.monotonic() - start < 5.0  # ...at the header deadline (loaded machines: slack)
        silent.close()
        trickle = socket.create_connection(("127.0.0.1", port), timeout=5)
        trickle.sendall(b"POST /navigator_reset HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: application/json\r\n"
                        b"Content-Length: 100\r\n\r\n{")
        start, reply = time.monotonic(), b""
        trickle.settimeout(0.1)
        while not reply and time.monotonic() - start < 8.0:  # a byte every 0.1 s: 100 bytes take 10 s > 0.6 s
            try:
                trickle.sendall(b" ")
            except OSError:
                break
            try:
                reply += trickle.recv(4096)
            except TimeoutError:
                continue
        assert reply.startswith(b"HTTP/1.1 408"), reply[:200]
        assert time.monotonic() - start < 8.0
        trickle.settimeout(2.0)
        while b"CANONNAV_BODY_TIMEOUT_S" not in reply:  # the JSON body may come in a second segment
            chunk = trickle.recv(4096)
            if not chunk:
                break
            reply += chunk
        assert b"CANONNAV_BODY_TIMEOUT_S" in reply, reply
        trickle.close()
        assert httpx.get(f"http://127.0.0.1:{port}/healthz", timeout=5).status_code == 200
    finally:
        server = getattr(app.state, "uvicorn_server", None)
        if server is not None:
            server.should_exit = True
        runner.join(timeout=15)


class _Uvicorn:
    """The app under a real uvicorn in a thread on a free loopback port (bounded start and stop)."""

    def __init__(self, app) -> None:
        import threading

        from canonnav.server import app as app_module

        self.app, self.port = app, _free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        sock = app_module.bind_socket("127.0.0.1", self.port)
        self.thread = threading.Thread(target=app_module._run_uvicorn, args=(app, sock), daemon=True)

    def __enter__(self):
        self.thread.start()
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline:
            try:
                if httpx.get(f"{self.url}/readyz", timeout=1).status_code == 200:
                    return self
            except httpx.HTTPError:
                time.sleep(0.05)
        raise RuntimeError("uvicorn did not start")

    def __exit__(self, *exc) -> None:
        self.app.state.uvicorn_server.should_exit = True
        self.thread.join(timeout=15)


@pytest.mark.slow
def test_a_queued_request_whose_client_left_is_dropped_before_planning(default_planner, example_form, example_png):
    """One slow plan holds the only slot; a second client sends a whole plan request and hangs up while it is
    queued: when the slot frees, that request is dropped (abandoned), not planned."""
    import threading

    from .test_concurrency import SlowPlanner

    slow = SlowPlanner(default_planner, delay_s=3.0)
    app = create_app(Settings(port=0, access_log=False, log_level="warning"), planner=slow)
    with _Uvicorn(app) as server:
        first = threading.Thread(target=lambda: httpx.post(f"{server.url}/v1/plan", data=example_form, timeout=30,
                                                             files={"image": ("a.png", example_png, "image/png")}))
        first.start()
        time.sleep(0.3)
        request = httpx.Client().build_request("POST", f"{server.url}/v1/plan", data=example_form,
                                               files={"image": ("a.png", example_png, "image/png")})
        body = request.read()
        head = f"POST /v1/plan HTTP/1.1\r\nHost: 127.0.0.1:{server.port}\r\n" + "".join(
            f"{k}: {v}\r\n" for k, v in request.headers.items() if k.lower() != "host") + "\r\n"
        gone = socket.create_connection(("127.0.0.1", server.port), timeout=5)
        gone.sendall(head.encode() + body)

        def gauge(name: str) -> float:
            text = httpx.get(f"{server.url}/metrics", timeout=5).text
            return float(re.search(rf"^{name} (\S+)$", text, re.M).group(1))

        deadline = time.monotonic() + 10
        while gauge("canonnav_plans_queued") < 1 and time.monotonic() < deadline:  # parsed, waiting for the slot
            time.sleep(0.05)
        assert gauge("canonnav_plans_queued") == 1
        gone.close()
        first.join(timeout=30)
        while gauge("canonnav_plans_abandoned") < 1 and time.monotonic() < deadline + 10:
            time.sleep(0.05)
        metrics = httpx.get(f"{server.url}/metrics", timeout=5).text
    assert "canonnav_plans_abandoned 1.0" in metrics, [ln for ln in metrics.splitlines() if "abandoned" in ln]
    assert slow.peak == 1


def test_settings_errors_name_the_variable_in_one_line(capsys, monkeypatch):
    from canonnav.cli import main
    from canonnav.server import app as app_module

    def must_not_serve(settings):
        raise AssertionError(f"served with {settings!r}")

    monkeypatch.setattr(app_module, "serve", must_not_serve)  # a setting that passed would serve forever
    for name, value in (("CANONNAV_PORT", "abc"), ("CANONNAV_PROVIDERS", "CUDAExecutionProvider"),
                        ("CANONNAV_TRUSTED_HOSTS", '["bad host"]'), ("CANONNAV_HEADER_TIMEOUT_S", "0")):
        with monkeypatch.context() as mp:
            mp.setenv(name, value)
            assert main(["serve"]) == 2
        err = capsys.readouterr().err
        assert len(err.splitlines()) == 1 and f"({name})" in err and err.startswith("canonnav: error: setting"), err


def test_uvicorn_gets_the_connection_limits(default_planner, monkeypatch):
    import uvicorn

    from canonnav.server import app as app_module

    seen = {}

    class Stop(Exception):
        pass

    def fake_server(config):
        seen.update(limit=config.limit_concurrency, keep_alive=config.timeout_keep_alive,
                    http=config.http, header=getattr(config.http, "header_timeout_s", None))
        raise Stop

    monkeypatch.setattr(app_module, "_uvicorn_server", fake_server)
    app = create_app(Settings(max_connections=7, keep_alive_s=3, header_timeout_s=2.5), planner=default_planner)
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        with pytest.raises(Stop):
            app_module._run_uvicorn(app, sock)
    assert seen["limit"] == 7 and seen["keep_alive"] == 3 and seen["header"] == 2.5
    assert issubclass(seen["http"], uvicorn.protocols.http.h11_impl.H11Protocol)
    json.dumps(seen, default=str)


# --- 13. the published contract and the server agree: a strict schemathesis run, bounded -----------------


@pytest.mark.slow
@pytest.mark.parametrize("token", [None, "ci-token"])
def test_strict_schemathesis_run_finds_nothing(token):
    """``st run --checks all`` (every check, tests/server/schemathesis.toml) against a real server, with and
    without a token; the soak (tests/server/soak.py) runs the same with >= 1,000 cases."""
    from .soak import Server, fuzz

    with Server(**({"CANONNAV_API_TOKEN": token} if token else {})) as server:
        result = fuzz(server, examples=8, seed=11)
    assert result["exit_status"] == 0 and result["unique_failures"] == 0, result["tail"]
    assert result["cases"] >= 50, result


@pytest.mark.slow
def test_a_body_still_arriving_when_the_shutdown_ends_gets_a_503(default_planner, example_form, caplog):
    """Graceful shutdown with requests in flight: one that is still sending its body when the timeout ends gets a
    503 shutting_down (not uvicorn's 500), and nothing is logged at ERROR."""
    app = create_app(Settings(port=0, access_log=False, log_level="warning", shutdown_timeout_s=1.0,
                              body_timeout_s=30.0), planner=default_planner)
    with caplog.at_level(logging.WARNING):
        server = _Uvicorn(app)
        with server:
            slow = socket.create_connection(("127.0.0.1", server.port), timeout=10)
            slow.sendall(f"POST /v1/plan HTTP/1.1\r\nHost: 127.0.0.1:{server.port}\r\nContent-Type: multipart/"
                         f"form-data; boundary=xx\r\nContent-Length: 100000\r\n\r\n--xx\r\n".encode())
            time.sleep(0.3)
            app.state.uvicorn_server.should_exit = True  # the graceful shutdown starts; the body never completes
            slow.settimeout(10)
            reply = b""
            while b"shutting_down" not in reply:
                chunk = slow.recv(4096)
                if not chunk:
                    break
                reply += chunk
            slow.close()
    assert reply.startswith(b"HTTP/1.1 503") and b"shutting_down" in reply, reply[:300]
    errors = [r for r in caplog.records if r.levelno >= logging.ERROR]
    assert not errors, [r.getMessage()[:200] for r in errors]


def _slow_heads(port: int, n: int) -> list[socket.socket]:
    """n connections that send the start of a request head and never the rest."""
    out = []
    for _ in range(n):
        s = socket.create_connection(("127.0.0.1", port), timeout=5)
        s.sendall(b"POST /v1/plan HTTP/1.1\r\nHost: 127.0.0.1\r\n")
        out.append(s)
    time.sleep(0.3)
    return out


@pytest.mark.slow
@pytest.mark.parametrize("slow_connections", [64, 128])
def test_slow_header_connections_do_not_lock_others_out(default_planner, example_form, example_png,
                                                         slow_connections):
    """Issue 33's attack: one local client opens 64 or 128 connections and sends their heads slowly (it used to
    fill CANONNAV_MAX_CONNECTIONS, 64, and every other request got a 503). Waiting for a head, they take no
    request's place: another client's plans go through."""
    app = create_app(Settings(port=0, access_log=False, log_level="error", header_timeout_s=30.0),
                     planner=default_planner)
    with _Uvicorn(app) as server:
        slow = _slow_heads(server.port, slow_connections)
        with httpx.Client(timeout=30) as client:
            codes = [client.post(f"{server.url}/v1/plan", data=example_form,
                                 files={"image": ("a.png", example_png, "image/png")}).status_code for _ in range(3)]
        for s in slow:
            s.close()
    assert codes == [200, 200, 200], codes


@pytest.mark.slow
def test_past_max_open_connections_a_new_one_is_closed_at_once(default_planner):
    app = create_app(Settings(port=0, access_log=False, log_level="error", header_timeout_s=30.0,
                              max_open_connections=8), planner=default_planner)
    with _Uvicorn(app) as server:
        slow = _slow_heads(server.port, 12)
        closed = 0
        for s in slow:
            s.settimeout(0.5)
            try:
                closed += s.recv(1) == b""
            except ConnectionResetError:  # closed with the client's bytes unread: a reset
                closed += 1
            except TimeoutError:
                pass
            s.close()
    assert closed == 4, closed  # 8 held open, the next 4 closed at once
