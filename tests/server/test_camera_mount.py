"""``roll_deg`` and ``yaw_deg`` on the HTTP API: the same Camera fields, defaults and refusals as the runtime."""

from __future__ import annotations

import cv2
import numpy as np
from fastapi.testclient import TestClient

from canonnav.runtime import Camera


def _post(client: TestClient, path: str, png: bytes, form: dict[str, str]):
    return client.post(path, data=form, files={"image": ("scene.png", png, "image/png")})


def test_plan_takes_roll_and_yaw_like_the_runtime(client, default_planner, example_png, example_form) -> None:
    form = {**example_form, "roll_deg": "6.5", "yaw_deg": "-8", "x_m": "0.3", "y_m": "-0.05"}
    out = _post(client, "/v1/plan", example_png, form)
    assert out.status_code == 200, out.text
    rgb = cv2.cvtColor(cv2.imdecode(np.frombuffer(example_png, np.uint8), cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
    f = {k: float(v) for k, v in form.items()}
    cam = Camera(f["fx"], f["fy"], f["cx"], f["cy"], f["pitch_deg"], f["height_m"], roll_deg=6.5, yaw_deg=-8.0,
                 x_m=0.3, y_m=-0.05)
    direct = default_planner.plan(rgb, cam, (f["goal_x"], f["goal_y"]), seed=0)
    np.testing.assert_allclose(out.json()["path"], direct.path, rtol=1e-6, atol=1e-9)
    level = _post(client, "/v1/plan", example_png, example_form).json()
    assert not np.allclose(level["path"], out.json()["path"])  # the fields are used, not dropped


def test_canonicalize_with_roll_differs_from_level(client, example_png, example_form) -> None:
    form = {k: v for k, v in example_form.items() if not k.startswith("goal") and k != "seed"}
    level = _post(client, "/v1/canonicalize", example_png, form).json()
    rolled = _post(client, "/v1/canonicalize", example_png, {**form, "roll_deg": "10"}).json()
    assert level["image_png"] != rolled["image_png"]


def test_bad_roll_or_yaw_is_a_422_naming_the_field(client, example_png, example_form) -> None:
    for field, value in (("roll_deg", "45"), ("roll_deg", "nan"), ("yaw_deg", "91"), ("yaw_deg", "left"),
                         ("x_m", "10.5"), ("y_m", "inf")):
        r = _post(client, "/v1/plan", example_png, {**example_form, field: value})
        assert r.status_code == 422, (field, value, r.text)
        assert r.json()["field"] == field
