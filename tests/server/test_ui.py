"""The camera-setup page (``/ui/``) and the endpoint it adds (``POST /v1/canonicalize``).

The page's ground projection (``server/ui/geometry.js``) is checked against OpenCV and the runtime's own warp
under node; the page itself is driven in Debian's chromium with Playwright (skipped, saying why, when either
is missing; ``.ci/run`` installs chromium). Regenerate the README's screenshot with

    UPDATE_UI_SCREENSHOT=1 python -m pytest -q tests/server/test_ui.py -k browser
"""

from __future__ import annotations

import argparse
import base64
import json
import math
import os
import shutil
import socket
import subprocess
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import cv2
import httpx
import numpy as np
import pytest
from fastapi.testclient import TestClient

from canonnav.runtime import Camera
from canonnav.runtime.canonicalize import canonical_maps, rotation_level_from_camera, within_lens_view
from canonnav.runtime.cli import CAMERA_FIELDS, camera_from_args
from canonnav.runtime.geometry import normalize_by_height, project_canonical
from canonnav.server.app import create_app
from canonnav.server.navdp import NavdpReset
from canonnav.server.page import UI_DIR
from canonnav.server.settings import Settings

ROOT = Path(__file__).resolve().parents[2]
EXAMPLES = ROOT / "examples"
TOKEN = "s3cret"
AUTH = {"Authorization": f"Bearer {TOKEN}"}
DOCS_SCREENSHOT = ROOT / "docs" / "ui" / "camera-setup.png"
CHROMIUM = os.environ.get("CHROMIUM") or shutil.which("chromium") or shutil.which("chromium-browser")
GROUND = [[1.0, 0.0], [2.5, 1.0], [5.0, -2.0], [8.0, 0.5], [12.0, 4.0], [3.0, -1.5]]  # robot frame, m


def camera_fields(camera: dict) -> dict[str, str]:
    form = {k: str(camera[k]) for k in ("fx", "fy", "cx", "cy", "pitch_deg", "height_m")}
    if camera.get("dist"):
        form["dist"] = json.dumps(camera["dist"])
    form.update({k: str(camera[k]) for k in ("roll_deg", "yaw_deg", "x_m", "y_m", "camera_model") if k in camera})
    return form


def load_camera(name: str) -> dict:
    return json.loads((EXAMPLES / f"{name}.json").read_text())


def decode_png(text: str, flags: int = cv2.IMREAD_UNCHANGED) -> np.ndarray:
    return cv2.imdecode(np.frombuffer(base64.b64decode(text), np.uint8), flags)


# --- POST /v1/canonicalize -----------------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["outdoor_path", "low_wide_distorted", "rolled_fisheye"])
def test_canonicalize_returns_the_runtime_warp(client: TestClient, default_planner, name: str) -> None:
    camera, png = load_camera(name), (EXAMPLES / f"{name}.png").read_bytes()
    r = client.post("/v1/canonicalize", files={"image": ("f.png", png, "image/png")}, data=camera_fields(camera))
    assert r.status_code == 200, r.text
    body = r.json()
    image = cv2.cvtColor(cv2.imread(str(EXAMPLES / f"{name}.png")), cv2.COLOR_BGR2RGB)
    cam = Camera(*(camera[k] for k in ("fx", "fy", "cx", "cy", "pitch_deg", "height_m")), dist=camera["dist"],
                 roll_deg=camera.get("roll_deg", 0.0), camera_model=camera.get("camera_model", "pinhole"))
    want, valid = default_planner.canonicalize(image, cam)
    np.testing.assert_array_equal(cv2.cvtColor(decode_png(body["image_png"]), cv2.COLOR_BGR2RGB), want)
    np.testing.assert_array_equal(decode_png(body["valid_png"]), valid.astype(np.uint8) * 255)
    c = default_planner.canonical
    assert body["canonical_camera"] == {"fx": c.fx, "fy": c.fy, "cx": c.cx, "cy": c.cy, "width": c.width,
                                        "height": c.height}
    assert body["horizon_row"] == c.cy and body["canonicalize"] is True
    assert body["valid_fraction"] == pytest.approx(valid.mean())
    assert set(body["timings_ms"]) == {"queue_wait", "decode", "canonicalize", "encode"}


@pytest.mark.parametrize(("field", "value", "words"), [
    ("pitch_deg", "95", ["pitch_deg", "95"]), ("cx", "600", ["cx", "600", "image centre"]),
    ("dist", "[1, 2]", ["dist", "length"]), ("height_m", "nan", ["height_m"]), ("fx", None, ["fx"])])
def test_canonicalize_names_the_bad_field(client: TestClient, example_png: bytes, field: str, value: str | None,
                                          words: list[str]) -> None:
    form = camera_fields(load_camera("outdoor_path"))
    if value is None:
        del form[field]
    else:
        form[field] = value
    r = client.post("/v1/canonicalize", files={"image": ("f.png", example_png, "image/png")}, data=form)
    assert r.status_code == 422, r.text
    body = r.json()
    assert body["field"] == field and all(w in body["detail"] for w in words), body


def test_canonicalize_refuses_a_non_image(client: TestClient) -> None:
    r = client.post("/v1/canonicalize", files={"image": ("f.png", b"GIF89a....", "image/png")},
                    data=camera_fields(load_camera("outdoor_path")))
    assert r.status_code == 415 and r.json()["field"] == "image"


def test_openapi_documents_canonicalize_and_the_unknown_q(client: TestClient, default_planner) -> None:
    schema = client.get("/openapi.json").json()
    op = schema["paths"]["/v1/canonicalize"]["post"]
    assert op["responses"]["200"]["content"]["application/json"]["schema"]["$ref"].endswith("CanonicalizeResponse")
    assert "422" in op["responses"] and op["summary"]
    assert not any(p.startswith("/ui") for p in schema["paths"]) and "/" not in schema["paths"]
    model = client.get("/v1/model").json()
    assert model["traversability"] == default_planner.manifest.traversability


# --- the page: served offline, open, guarded by the host check -----------------------------------------------


def test_page_is_open_but_the_api_needs_the_token(default_planner, example_png: bytes) -> None:
    with TestClient(create_app(Settings(api_token=TOKEN), planner=default_planner)) as c:
        root = c.get("/", follow_redirects=False)
        assert root.status_code == 307 and root.headers["location"] == "ui/"
        assert c.get("/ui", follow_redirects=False).status_code in (307, 308)
        page = c.get("/ui/")
        assert page.status_code == 200 and "CanonNav camera setup" in page.text
        assert "default-src 'self'" in page.headers["content-security-policy"]
        for name in ("app.js", "camera.js", "geometry.js", "draw.js", "style.css", "favicon.svg", "example.jpg",
                     "example.json"):
            assert c.get(f"/ui/{name}").status_code == 200, name
        icon = c.get("/favicon.ico")  # what a browser asks the root for
        assert icon.status_code == 200 and icon.headers["content-type"] == "image/svg+xml"
        assert icon.content == (UI_DIR / "favicon.svg").read_bytes() and 'rel="icon" href="favicon.svg"' in page.text
        assert c.get("/ui/missing.js").status_code == 401  # only the page's own files are open
        form = camera_fields(load_camera("outdoor_path"))
        files = {"image": ("f.png", example_png, "image/png")}
        assert c.post("/v1/canonicalize", files=files, data=form).status_code == 401
        assert c.post("/v1/canonicalize", files=files, data=form, headers=AUTH).status_code == 200
        assert c.get("/ui/", headers={"Host": "evil.example"}).status_code == 400


def test_page_assets_are_all_local() -> None:
    names = sorted(p.name for p in UI_DIR.iterdir())
    assert names == ["app.js", "camera.js", "draw.js", "example.jpg", "example.json", "favicon.svg", "geometry.js",
                     "index.html", "style.css"]
    for path in UI_DIR.iterdir():
        if path.suffix == ".jpg":
            continue
        text = path.read_text().replace('xmlns="http://www.w3.org/2000/svg"', "")  # a name, not a fetch
        assert "http://" not in text and "https://" not in text and "//cdn" not in text, path.name
    pyproject = (ROOT / "pyproject.toml").read_text()
    assert '"canonnav.server" = ["ui/*"' in pyproject  # the wheel carries them


def test_shipped_example_is_outdoor_path() -> None:
    """The page's example (package data: an installed package has no examples/) is examples/outdoor_path: the
    same camera, and its image as a quality-90 JPEG. Regenerate it with

        python -c "import cv2; cv2.imwrite('server/ui/example.jpg', cv2.imread('examples/outdoor_path.png'),
                   [cv2.IMWRITE_JPEG_QUALITY, 90])"

    and server/ui/example.json as a copy of examples/outdoor_path.json (its description says where it came from).
    """
    shipped, original = json.loads((UI_DIR / "example.json").read_text()), load_camera("outdoor_path")
    assert {k: v for k, v in shipped.items() if k != "description"} == \
        {k: v for k, v in original.items() if k != "description"}
    data = (UI_DIR / "example.jpg").read_bytes()
    assert data[:3] == b"\xff\xd8\xff" and len(data) < 100_000
    jpeg, png = cv2.imread(str(UI_DIR / "example.jpg")), cv2.imread(str(EXAMPLES / "outdoor_path.png"))
    assert jpeg.shape == png.shape == (*original["image_size"][::-1], 3)
    assert cv2.PSNR(jpeg, png) > 38


# --- geometry.js against OpenCV and the runtime's warp (node) ------------------------------------------------


def run_js(cameras: dict[str, dict], canonical: dict) -> dict:
    node = shutil.which("node")
    if node is None:
        pytest.skip("node is not installed (.ci/run installs nodejs)")
    script = f"""
        const g = require({json.dumps(str(UI_DIR / "geometry.js"))});
        const cams = {json.dumps(cameras)}, canonical = {json.dumps(canonical)}, pts = {json.dumps(GROUND)};
        const out = {{}};
        for (const [name, cam] of Object.entries(cams)) {{
          const px = pts.map((p) => g.projectGround(p, cam));
          out[name] = {{ px, back: px.map((p) => p && g.pixelToGround(p[0], p[1], cam)),
                        horizon: g.projectLevel(0, 0, 1, cam),
                        canon: pts.map((p) => g.projectGround(
                          p, g.canonicalCamera(canonical, cam.height_m, [cam.x_m, cam.y_m]))) }};
        }}
        console.log(JSON.stringify(out));"""
    done = subprocess.run([node, "-e", script], capture_output=True, text=True, timeout=30, check=True)
    return json.loads(done.stdout)


def js_camera(camera: dict) -> dict:
    keys = ("fx", "fy", "cx", "cy", "pitch_deg", "height_m", "dist")
    return {**{k: camera[k] for k in keys}, **{k: camera.get(k, 0.0) for k in ("roll_deg", "yaw_deg", "x_m", "y_m")},
            "camera_model": camera.get("camera_model", "pinhole"),
            "width": camera["image_size"][0], "height": camera["image_size"][1]}


def bilinear(a: np.ndarray, u: float, v: float) -> float:
    u0, v0 = int(math.floor(u)), int(math.floor(v))
    fu, fv = u - u0, v - v0
    return float((1 - fv) * ((1 - fu) * a[v0, u0] + fu * a[v0, u0 + 1]) + fv * ((1 - fu) * a[v0 + 1, u0]
                                                                                + fu * a[v0 + 1, u0 + 1]))


def test_js_projection_matches_opencv_and_the_runtime(default_planner) -> None:
    pitched_up = {**load_camera("outdoor_path"), "pitch_deg": -5.0, "height_m": 1.2}
    mounted = {**load_camera("low_wide_distorted"), "pitch_deg": 8.0, "roll_deg": 9.0, "yaw_deg": -12.0, "x_m": 0.4,
               "y_m": -0.15}
    cameras = {"pinhole": load_camera("outdoor_path"), "distorted": load_camera("low_wide_distorted"),
               "pitched_up": pitched_up, "rolled_yawed": mounted, "rolled_fisheye": load_camera("rolled_fisheye"),
               "folding_fisheye": {**load_camera("rolled_fisheye"), "dist": [-0.3, 0.0, 0.0, 0.0], "yaw_deg": 45.0}}
    canonical = default_planner.canonical
    got = run_js({k: js_camera(v) for k, v in cameras.items()}, default_planner.manifest.summary()["canonical_camera"])
    for name, c in cameras.items():
        cam = Camera(*(c[k] for k in ("fx", "fy", "cx", "cy", "pitch_deg", "height_m")), dist=c["dist"],
                     image_size=tuple(c["image_size"]), roll_deg=c.get("roll_deg", 0.0), yaw_deg=c.get("yaw_deg", 0.0),
                     x_m=c.get("x_m", 0.0), y_m=c.get("y_m", 0.0), camera_model=c.get("camera_model", "pinhole"))
        h, ground = cam.height_m, np.array(GROUND)
        rel = ground - [cam.x_m, cam.y_m]  # the camera's ground frame
        level = np.stack([-rel[:, 1], np.full(len(rel), h), rel[:, 0]], axis=-1)  # (M, 3) X right, Y down
        rotation = rotation_level_from_camera(cam.pitch_deg, 0.0, cam.roll_deg, cam.yaw_deg)
        rvec, _ = cv2.Rodrigues(rotation.T)  # level -> source camera
        if cam.fisheye:  # OpenCV's fisheye projection; the page draws only what the lens sees
            want, _ = cv2.fisheye.projectPoints(level.reshape(-1, 1, 3), rvec, np.zeros(3), cam.K(), cam.dist_array())
            src = level @ rotation  # source-camera rays (R^T applied to each row)
            seen = within_lens_view(src[:, :2] / src[:, 2:], cam) & (src[:, 2] > 0)
            assert [p is not None for p in got[name]["px"]] == seen.tolist(), name
            assert 3 <= seen.sum() < len(seen) or name == "rolled_fisheye", (name, seen)
        else:
            want, _ = cv2.projectPoints(level, rvec, np.zeros(3), cam.K(), cam.dist_array())
            seen = np.ones(len(ground), bool)
        px = np.array([p for p in got[name]["px"] if p is not None])
        np.testing.assert_allclose(px, want.reshape(-1, 2)[seen], atol=1e-6, err_msg=name)
        back = np.array([b for b in got[name]["back"] if b is not None])
        np.testing.assert_allclose(back, ground[seen], atol=1e-6, err_msg=name)
        if cam.roll_deg == cam.yaw_deg == 0.0:
            assert got[name]["horizon"][1] == pytest.approx(cam.cy - cam.fy * math.tan(math.radians(cam.pitch_deg)))
        uv, _ = project_canonical(normalize_by_height(rel, h), canonical)  # Eq. 5
        np.testing.assert_allclose(np.array(got[name]["canon"]), uv, atol=1e-9, err_msg=name)
        # The runtime's Eq. 3 warp takes each canonical pixel to the source pixel geometry.js draws it at.
        map_x, map_y, valid = canonical_maps(cam, canonical)
        seen = [(u, v, src) for (u, v), src in zip(uv, got[name]["px"])
                if 0 <= u < canonical.width - 1 and 0 <= v < canonical.height - 1 and valid[int(v), int(u)]
                and src is not None]
        assert len(seen) >= 3, (name, seen)
        for u, v, src in seen:
            assert (bilinear(map_x, u, v), bilinear(map_y, u, v)) == pytest.approx(tuple(src), abs=0.05), name


def test_js_hfov_is_the_examples_camera() -> None:
    """The hFoV field's camera: hfov 80 deg on 640x480 is outdoor_path's pinhole (examples/make_examples.py), 190
    deg the rolled fisheye's equidistant focal length; and hfovDeg inverts it."""
    node = shutil.which("node")
    if node is None:
        pytest.skip("node is not installed (.ci/run installs nodejs)")
    script = f"""
        const g = require({json.dumps(str(UI_DIR / "geometry.js"))});
        const pin = g.intrinsicsFromHfov(80, 640, 480), fish = g.intrinsicsFromHfov(190, 640, 480, "fisheye");
        console.log(JSON.stringify({{ pin, fish, back: [g.hfovDeg(pin.fx, 640), g.hfovDeg(fish.fx, 640, "fisheye"),
                                                      g.hfovDeg(320, 640)] }}));"""
    out = json.loads(subprocess.run([node, "-e", script], capture_output=True, text=True, timeout=30,
                                    check=True).stdout)
    pinhole, fisheye = load_camera("outdoor_path"), load_camera("rolled_fisheye")
    assert out["pin"] == pytest.approx({k: pinhole[k] for k in ("fx", "fy", "cx", "cy")}, rel=1e-12)
    assert out["pin"]["fx"] == pytest.approx(381.4, abs=0.05)
    assert out["fish"] == pytest.approx({k: fisheye[k] for k in ("fx", "fy", "cx", "cy")}, rel=1e-12)
    assert out["back"] == pytest.approx([80.0, 190.0, 90.0], rel=1e-12)


def test_js_fisheye_clicks_round_trip_or_see_nothing() -> None:
    """Every pixel of the rolled fisheye example either maps to a ground point that projects back onto it, or
    (above the horizon, beyond the lens's fold in the image's corners) to nothing: never a mirrored point."""
    node = shutil.which("node")
    if node is None:
        pytest.skip("node is not installed (.ci/run installs nodejs)")
    cam = js_camera(load_camera("rolled_fisheye"))
    script = f"""
        const g = require({json.dumps(str(UI_DIR / "geometry.js"))});
        const cam = {json.dumps(cam)}, out = {{ none: 0, ok: 0, worst: 0 }};
        for (let v = 0; v < cam.height; v += 6) for (let u = 0; u < cam.width; u += 6) {{
          const p = g.pixelToGround(u, v, cam);
          if (p === null) {{ out.none++; continue; }}
          const back = g.projectGround(p, cam);
          out.worst = Math.max(out.worst, back ? Math.hypot(back[0] - u, back[1] - v) : Infinity);
          out.ok++;
        }}
        console.log(JSON.stringify(out));"""
    done = subprocess.run([node, "-e", script], capture_output=True, text=True, timeout=30, check=True)
    out = json.loads(done.stdout)
    assert out["ok"] > 2000 and out["none"] > 500 and out["worst"] < 1e-6, out


# --- the page in a real browser -------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def ui_url(default_planner) -> Iterator[str]:
    """``canonnav serve``'s app with a token, in-process on a free loopback port (uvicorn in a thread)."""
    import uvicorn

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    app = create_app(Settings(api_token=TOKEN, port=port, access_log=False), planner=default_planner)
    server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=port, log_level="warning", lifespan="on"))
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    deadline = time.monotonic() + 30
    while not server.started and time.monotonic() < deadline:
        time.sleep(0.05)
    assert server.started, "uvicorn did not start"
    yield f"http://127.0.0.1:{port}"
    server.should_exit = True
    thread.join(10)


@pytest.fixture(scope="module")
def browser() -> Iterator[object]:
    sync_api = pytest.importorskip("playwright.sync_api", reason="playwright is not installed (the test extra)")
    if CHROMIUM is None:
        pytest.skip("chromium is not installed (apt-get install chromium; .ci/run does) or set CHROMIUM=path")
    with sync_api.sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=["--no-sandbox"])
        yield b
        b.close()


def dataset(page, selector: str, key: str) -> object:
    return page.eval_on_selector(selector, f"el => el.dataset.{key}")


def wait_plan(page, after: int) -> int:
    page.wait_for_function("(n) => +document.querySelector('#canonical').dataset.planSeq > n && "
                           "document.body.dataset.busy === '0'", arg=after, timeout=60_000)
    return int(dataset(page, "#canonical", "planSeq"))


def wait_frame(page, name: str) -> int:
    """Wait until the page shows the frame ``name``; the plans so far (the next one is of this frame)."""
    page.wait_for_function("(n) => window.canonnavUI.imageName === n", arg=name, timeout=30_000)
    return int(page.evaluate("window.canonnavUI.planSeq"))


def load_frame(page, name: str) -> int:
    """Give the page examples/<name>.json and .png once its own example is shown; the plans so far."""
    wait_frame(page, "example.jpg")
    page.set_input_files("#camera-file", str(EXAMPLES / f"{name}.json"))
    page.set_input_files("#image-file", str(EXAMPLES / f"{name}.png"))
    return wait_frame(page, f"{name}.png")


@pytest.mark.slow
def test_browser_opens_on_the_example(browser, ui_url: str) -> None:
    """A first visit shows the shipped example with its camera and the first-step hint, and plans it once the
    token is in; the hFoV field sets a centred pinhole for the frame and follows fx."""
    camera, errors, failed = load_camera("outdoor_path"), [], []
    page = browser.new_page(viewport={"width": 1400, "height": 820})
    page.on("pageerror", lambda exc: errors.append(str(exc)))
    page.on("response", lambda r: r.status >= 400 and failed.append(f"{r.status} {r.url}"))
    page.goto(f"{ui_url}/")
    wait_frame(page, "example.jpg")
    hint = page.text_content("#first-step")
    assert "upload your own frame" in hint and "download the camera JSON" in hint
    assert page.is_visible("#first-step") and page.locator("#first-step").bounding_box()["y"] < 100
    for key in ("fx", "fy", "cx", "cy", "pitch_deg", "height_m"):
        assert float(page.input_value(f"#{key}")) == camera[key], key
    assert (float(page.input_value("#goal_x")), float(page.input_value("#goal_y"))) == tuple(camera["goal"])
    assert page.text_content("#image-size").startswith("640 x 480") and page.input_value("#hfov_deg") == "80"
    assert page.eval_on_selector("link[rel=icon]", "el => el.href") == f"{ui_url}/ui/favicon.svg"
    page.fill("#token", TOKEN)
    page.dispatch_event("#token", "change")
    seq = wait_plan(page, 0)
    form = {**camera_fields(camera), "goal_x": "8.0", "goal_y": "0.5", "seed": "0"}
    answer = httpx.post(f"{ui_url}/v1/plan", headers=AUTH, data=form, timeout=60,
                        files={"image": ("e.jpg", (UI_DIR / "example.jpg").read_bytes(), "image/jpeg")}).json()
    assert json.loads(dataset(page, "#canonical", "pathEnd")) == pytest.approx(answer["path"][-1], abs=1e-12)

    page.fill("#hfov_deg", "60")
    assert float(page.input_value("#fx")) == pytest.approx(320 / math.tan(math.radians(30)), rel=1e-12)
    page.fill("#cx", "300")
    page.fill("#hfov_deg", "80")  # fx = fy = (W/2) / tan(hfov/2), the principal point back at the centre
    cam = {k: float(page.input_value(f"#{k}")) for k in ("fx", "fy", "cx", "cy")}
    assert cam["fx"] == pytest.approx(381.4, abs=0.05) and cam["fx"] == pytest.approx(camera["fx"], rel=1e-12)
    assert (cam["fy"], cam["cx"], cam["cy"]) == (cam["fx"], 319.5, 239.5)
    wait_plan(page, seq)
    page.fill("#fx", "320")
    assert page.input_value("#hfov_deg") == "90"
    assert "error" not in page.get_attribute("#status", "class"), page.text_content("#status")
    assert not errors and failed == [f"401 {ui_url}/v1/model"], (errors, failed)  # before the token only
    page.close()


@pytest.mark.slow
def test_browser_plans_like_the_api(browser, ui_url: str, default_planner, tmp_path: Path) -> None:
    camera, errors, foreign = load_camera("outdoor_path"), [], []
    page = browser.new_page(viewport={"width": 1400, "height": 820}, accept_downloads=True)
    page.on("pageerror", lambda exc: errors.append(str(exc)))
    page.on("request", lambda req: None if req.url.startswith((ui_url, "data:", "blob:")) else foreign.append(req.url))
    page.goto(f"{ui_url}/")
    assert page.url == f"{ui_url}/ui/"
    page.fill("#token", TOKEN)
    page.dispatch_event("#token", "change")
    seq = wait_plan(page, load_frame(page, "outdoor_path"))

    # The grid redraws at once when the pitch changes (before any answer), and the plan is requested again.
    page.fill("#pitch_deg", "8")
    horizon = float(dataset(page, "#source", "horizonV"))
    assert horizon == pytest.approx(camera["cy"] - camera["fy"] * math.tan(math.radians(8.0)), abs=1e-9)
    seq = wait_plan(page, seq)
    page.fill("#pitch_deg", "12")

    # A click on the ground of the source frame sets the goal there (pinhole: Xs / Zs with the pitch).
    cam = Camera(*(camera[k] for k in ("fx", "fy", "cx", "cy", "pitch_deg", "height_m")))
    rvec, _ = cv2.Rodrigues(rotation_level_from_camera(cam.pitch_deg).T)
    (u, v), = cv2.projectPoints(np.array([[-1.0, cam.height_m, 5.0]]), rvec, np.zeros(3), cam.K(), None)[0][:, 0]
    box = page.locator("#source").bounding_box()
    page.mouse.click(box["x"] + u * box["width"] / 640, box["y"] + v * box["height"] / 480)
    goal = (float(page.input_value("#goal_x")), float(page.input_value("#goal_y")))
    assert goal == pytest.approx((5.0, 1.0), abs=0.15)
    page.fill("#goal_x", str(camera["goal"][0]))
    page.fill("#goal_y", str(camera["goal"][1]))
    wait_plan(page, seq)

    # The drawn path ends where the API's plan for the same request (seed 0) ends, at its Eq. 5 pixel.
    form = {**camera_fields(camera), "goal_x": "8.0", "goal_y": "0.5", "seed": "0"}
    answer = httpx.post(f"{ui_url}/v1/plan", headers=AUTH, data=form, timeout=60,
                        files={"image": ("f.png", (EXAMPLES / "outdoor_path.png").read_bytes(), "image/png")}).json()
    end = answer["path"][-1]
    assert json.loads(dataset(page, "#canonical", "pathEnd")) == pytest.approx(end, abs=1e-12)
    scale = int(dataset(page, "#canonical", "scale"))
    uv, _ = project_canonical(normalize_by_height(np.array(end), cam.height_m), default_planner.canonical)
    drawn = json.loads(dataset(page, "#canonical", "pathEndPx"))
    assert drawn == pytest.approx((uv * scale + (scale - 1) / 2).tolist(), abs=1e-6)
    assert "error" not in page.get_attribute("#status", "class"), page.text_content("#status")

    # The downloaded camera JSON is what the CLI's --camera and the NavDP reset take.
    with page.expect_download() as download:
        page.click("#download")
    saved = tmp_path / "camera.json"
    download.value.save_as(saved)
    data = json.loads(saved.read_text())
    assert {k: data[k] for k in ("fx", "fy", "cx", "cy", "pitch_deg", "height_m", "dist", "image_size", "goal")} \
        == {k: camera[k] for k in ("fx", "fy", "cx", "cy", "pitch_deg", "height_m", "dist", "image_size", "goal")}
    flags = {k: None for k in (*CAMERA_FIELDS, "goal")}  # no flag given: the file alone
    parsed, goal = camera_from_args(argparse.Namespace(camera=saved, **flags))
    assert parsed == Camera(**{k: camera[k] for k in ("fx", "fy", "cx", "cy", "pitch_deg", "height_m")},
                            image_size=(640, 480)) and goal == (8.0, 0.5)
    reset = NavdpReset.model_validate(data)
    assert reset.intrinsic[0][0] == camera["fx"] and reset.pitch_deg == camera["pitch_deg"]

    page.screenshot(path=str(tmp_path / "camera-setup.png"), full_page=True)
    if os.environ.get("UPDATE_UI_SCREENSHOT"):  # the README's copy, recompressed
        DOCS_SCREENSHOT.parent.mkdir(parents=True, exist_ok=True)
        shot = cv2.imread(str(tmp_path / "camera-setup.png"))
        assert cv2.imwrite(str(DOCS_SCREENSHOT), shot, [cv2.IMWRITE_PNG_COMPRESSION, 9])
    assert not errors and not foreign, (errors, foreign)
    page.close()


@pytest.mark.slow
def test_browser_plans_a_rolled_fisheye_like_the_api(browser, ui_url: str, tmp_path: Path) -> None:
    """The camera file's lens model reaches the page's fields, its requests and its download."""
    camera, errors = load_camera("rolled_fisheye"), []
    page = browser.new_page(viewport={"width": 1400, "height": 820}, accept_downloads=True)
    page.on("pageerror", lambda exc: errors.append(str(exc)))
    page.goto(f"{ui_url}/ui/")
    page.fill("#token", TOKEN)
    page.dispatch_event("#token", "change")
    wait_plan(page, load_frame(page, "rolled_fisheye"))
    assert page.input_value("#camera_model") == "fisheye"
    assert page.input_value("#hfov_deg") == "190"  # equidistant: W / fx radians
    form = {**camera_fields(camera), "goal_x": str(camera["goal"][0]), "goal_y": str(camera["goal"][1]), "seed": "0"}
    answer = httpx.post(f"{ui_url}/v1/plan", headers=AUTH, data=form, timeout=60,
                        files={"image": ("f.png", (EXAMPLES / "rolled_fisheye.png").read_bytes(), "image/png")}).json()
    assert json.loads(dataset(page, "#canonical", "pathEnd")) == pytest.approx(answer["path"][-1], abs=1e-12)
    with page.expect_download() as download:
        page.click("#download")
    saved = tmp_path / "camera.json"
    download.value.save_as(saved)
    data = json.loads(saved.read_text())
    assert (data["camera_model"], data["dist"], data["roll_deg"]) == ("fisheye", camera["dist"], camera["roll_deg"])
    assert "error" not in page.get_attribute("#status", "class"), page.text_content("#status")
    assert not errors, errors
