"""Fisheye cameras (``camera_model``) on every entry point: the HTTP forms, the NavDP reset and its settings, the
CLI and the load-test scene reader; the same Camera field, default and refusals as the runtime."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from fastapi.testclient import TestClient

from canonnav.runtime import Camera
from canonnav.runtime.cli import read_image
from canonnav.server.app import create_app
from canonnav.server.settings import Settings

from .test_navdp import INTRINSIC, frames, step_request

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
FISHEYE_PNG = EXAMPLES / "rolled_fisheye.png"
META = json.loads((EXAMPLES / "rolled_fisheye.json").read_text())


def _form(**extra: str) -> dict[str, str]:
    form = {k: str(META[k]) for k in ("fx", "fy", "cx", "cy", "pitch_deg", "height_m", "roll_deg", "camera_model")}
    return {**form, "dist": json.dumps(META["dist"]), "goal_x": str(META["goal"][0]),
            "goal_y": str(META["goal"][1]), "seed": "0", **extra}


def _post(client: TestClient, path: str, form: dict[str, str]):
    return client.post(path, data=form, files={"image": ("scene.png", FISHEYE_PNG.read_bytes(), "image/png")})


def _camera() -> Camera:
    return Camera(META["fx"], META["fy"], META["cx"], META["cy"], META["pitch_deg"], META["height_m"],
                  dist=META["dist"], roll_deg=META["roll_deg"], camera_model="fisheye")


def test_plan_of_the_fisheye_example_equals_the_runtime_plan(client, default_planner) -> None:
    out = _post(client, "/v1/plan", _form())
    assert out.status_code == 200, out.text
    direct = default_planner.plan(read_image(FISHEYE_PNG), _camera(), META["goal"], seed=0, warn=False)
    np.testing.assert_allclose(out.json()["path"], direct.path, rtol=1e-6, atol=1e-9)
    pinhole = _post(client, "/v1/plan", _form(camera_model="pinhole"))  # the same coefficients as OpenCV's
    assert pinhole.status_code == 200 and pinhole.json()["path"] != out.json()["path"]  # the model is used


def test_canonicalize_takes_the_camera_model(client) -> None:
    form = {k: v for k, v in _form().items() if not k.startswith("goal") and k != "seed"}
    fish = _post(client, "/v1/canonicalize", form).json()
    pin = _post(client, "/v1/canonicalize", {**form, "camera_model": "pinhole"}).json()
    assert fish["image_png"] != pin["image_png"]


@pytest.mark.parametrize(("extra", "field"), [
    ({"dist": "[0.1, 0, 0, 0, 0]"}, "dist"),  # five coefficients: not a fisheye's
    ({"dist": "[0.1, 0]"}, "dist"),
    ({"camera_model": "kannala"}, "camera_model"),
])
def test_a_lens_that_does_not_fit_its_model_is_a_422_naming_the_field(client, extra, field) -> None:
    r = _post(client, "/v1/plan", _form(**extra))
    assert r.status_code == 422, r.text
    assert r.json()["field"] == field


def test_a_fisheye_without_coefficients_is_a_422_naming_dist(client) -> None:
    form = {k: v for k, v in _form().items() if k != "dist"}
    r = _post(client, "/v1/plan", form)
    assert r.status_code == 422 and r.json()["field"] == "dist" and "needs dist" in r.json()["detail"], r.text


def test_navdp_reset_takes_a_fisheye_and_its_settings_default(default_planner) -> None:
    k = [0.02, -0.01, 0.003, -0.001]
    with TestClient(create_app(Settings(), planner=default_planner)) as nav:
        body = {"intrinsic": INTRINSIC.tolist(), "batch_size": 1, "camera_model": "fisheye", "dist": k}
        assert nav.post("/navigator_reset", json=body).status_code == 200
        cam = nav.app.state.navdp.session.camera
        assert cam.fisheye and cam.dist == tuple(k)
        step = nav.post("/pointgoal_step", **step_request(frames(1), np.array([[3.0, 0.0]])))
        assert step.status_code == 200, step.text
        bad = nav.post("/navigator_reset", json={**body, "dist": [0.1, 0.0, 0.0, 0.0, 0.0]})
        assert bad.status_code == 422 and bad.json()["field"] == "dist", bad.text
    with TestClient(create_app(Settings(navdp_camera_model="fisheye", navdp_dist=k), planner=default_planner)) as nav:
        assert nav.post("/navigator_reset", json={"intrinsic": INTRINSIC.tolist(), "batch_size": 1}).status_code == 200
        assert nav.app.state.navdp.session.camera.fisheye
        # another model in the body does not take the settings' coefficients (k1..k4 are not k1 k2 p1 p2)
        body = {"intrinsic": INTRINSIC.tolist(), "batch_size": 1, "camera_model": "pinhole"}
        assert nav.post("/navigator_reset", json=body).status_code == 200
        assert nav.app.state.navdp.session.camera.dist is None
    with TestClient(create_app(Settings(navdp_dist=[-0.1, 0.01, 0.0, 0.0, 0.0]), planner=default_planner)) as nav:
        body = {"intrinsic": INTRINSIC.tolist(), "batch_size": 1, "camera_model": "fisheye"}
        bad = nav.post("/navigator_reset", json=body)
        assert bad.status_code == 422 and bad.json()["field"] == "dist", bad.text


def test_navdp_settings_refuse_a_fisheye_without_four_coefficients() -> None:
    with pytest.raises(ValueError, match="navdp_dist / navdp_camera_model"):
        Settings(navdp_camera_model="fisheye")
    with pytest.raises(ValueError, match="exactly 4"):
        Settings(navdp_camera_model="fisheye", navdp_dist=[0.1, 0.0, 0.0])


def test_cli_plans_the_fisheye_example_and_names_a_bad_lens(tmp_path, capsys) -> None:
    from canonnav.cli.main import main

    args = ["plan", "--image", str(FISHEYE_PNG), "--camera", str(EXAMPLES / "rolled_fisheye.json"), "--seed", "0",
            "--json"]
    assert main(args) == 0
    path = json.loads(capsys.readouterr().out)["path"]
    assert len(path) == 16
    assert main([*args, "--camera-model", "pinhole"]) == 0  # the flag overrides the file
    assert json.loads(capsys.readouterr().out)["path"] != path
    assert main([*args, "--dist", "0.1", "0", "0", "0", "0"]) == 2
    assert "exactly 4 coefficients" in capsys.readouterr().err


def test_loadtest_scene_carries_the_lens_and_mount(tmp_path) -> None:
    pytest.importorskip("httpx")
    from canonnav.server.loadtest import load_scene

    scene = load_scene(FISHEYE_PNG, EXAMPLES / "rolled_fisheye.json", None)
    assert scene.camera.fisheye and scene.camera.roll_deg == META["roll_deg"]
    assert scene.form["camera_model"] == "fisheye" and json.loads(scene.form["dist"]) == META["dist"]
