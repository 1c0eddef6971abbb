"""The NavDP planner-server protocol, driven the way InternRobotics/NavDP's ``client_utils.py`` drives it:
JSON resets, a multipart step with ``image`` (batch frames stacked vertically, cv2-encoded JPEG),
``depth`` (16-bit PNG) and ``goal_data``; responses of shape (B, T, 3), (B, K, T, 3), (B, K)."""

from __future__ import annotations

import dataclasses
import io
import json
import time
from pathlib import Path

import cv2
import numpy as np
import pytest
from fastapi.testclient import TestClient

from canonnav.runtime import InputError
from canonnav.server import navdp, service
from canonnav.server.app import create_app
from canonnav.server.settings import Settings

W, H = 320, 240
INTRINSIC = np.array([[220.0, 0.0, 159.5], [0.0, 220.0, 119.5], [0.0, 0.0, 1.0]])


@pytest.fixture
def nav(default_planner):
    """A fresh app per test (the NavDP session is server state)."""
    with TestClient(create_app(Settings(navdp_pitch_deg=5.0, navdp_height_m=0.45), planner=default_planner)) as c:
        yield c


def reset(client: TestClient, batch_size: int, **extra: object) -> dict:
    r = client.post("/navigator_reset", json={"intrinsic": INTRINSIC.tolist(), "stop_threshold": -0.5,
                                              "batch_size": batch_size, **extra})
    assert r.status_code == 200, r.text
    return r.json()


def step_request(rgb_images: np.ndarray, goals: np.ndarray, **extra: str) -> dict:
    """The multipart body of NavDP's ``pointgoal_step`` client call."""
    concat_images = np.concatenate(list(rgb_images), axis=0)
    concat_depths = np.ones((concat_images.shape[0], concat_images.shape[1]), np.float32)
    _, rgb = cv2.imencode(".jpg", concat_images)
    depth = np.clip(concat_depths * 10000.0, 0, 65535.0).astype(np.uint16)
    _, depth_png = cv2.imencode(".png", depth)
    files = {"image": ("image.jpg", io.BytesIO(rgb.tobytes()).getvalue(), "image/jpeg"),
             "depth": ("depth.png", io.BytesIO(depth_png.tobytes()).getvalue(), "image/png")}
    data = {"goal_data": json.dumps({"goal_x": goals[:, 0].tolist(), "goal_y": goals[:, 1].tolist()}),
            "depth_time": str(time.time()), "rgb_time": str(time.time()), **extra}
    return {"files": files, "data": data}


def frames(batch: int, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 256, (batch, H, W, 3), dtype=np.uint8)


def test_reset_and_step_shapes(nav: TestClient, default_planner) -> None:
    assert reset(nav, 3) == {"algo": "canonnav"}
    goals = np.array([[3.0, 0.0], [2.0, 1.0], [4.0, -1.0]])
    r = nav.post("/pointgoal_step", **step_request(frames(3), goals))
    assert r.status_code == 200, r.text
    out = r.json()
    k, t = default_planner.num_candidates, default_planner.num_waypoints
    trajectory, all_trajectory, values = (np.asarray(out[key]) for key in ("trajectory", "all_trajectory",
                                                                           "all_values"))
    assert trajectory.shape == (3, t, 3) and all_trajectory.shape == (3, k, t, 3) and values.shape == (3, k)
    for b in range(3):  # the selected trajectory is the best-scored candidate
        np.testing.assert_allclose(trajectory[b], all_trajectory[b, np.argmax(values[b])])
    xy = trajectory[..., :2]
    steps = np.diff(xy, axis=1, prepend=0.0 * xy[:, :1])
    np.testing.assert_allclose(trajectory[..., 2], np.arctan2(steps[..., 1], steps[..., 0]), atol=1e-9)


def test_with_yaw() -> None:
    path = np.array([[1.0, 0.0], [1.0, 1.0], [1.0, 1.0], [0.0, 1.0]])
    np.testing.assert_allclose(navdp.with_yaw(path)[:, 2], [0.0, np.pi / 2, np.pi / 2, np.pi])
    assert navdp.with_yaw(np.zeros((2, 5, 4, 2))).shape == (2, 5, 4, 3)


def test_stacked_frames_reach_the_planner_in_order(nav: TestClient, monkeypatch: pytest.MonkeyPatch) -> None:
    """Frame b of the stack is planned with goal b, previous path b, and the client's channel order."""
    seen: list[tuple[np.ndarray, np.ndarray, object]] = []
    real = navdp.plan_or_422

    def spy(planner, fields, image, camera, goal, previous_path=None, seed=None):
        seen.append((image, np.asarray(goal), previous_path))
        assert camera.image_size == (W, H) and camera.pitch_deg == 5.0 and camera.height_m == 0.45
        return real(planner, fields, image, camera, goal, previous_path=previous_path, seed=seed)

    monkeypatch.setattr(navdp, "plan_or_422", spy)
    reset(nav, 2)
    images = np.zeros((2, H, W, 3), np.uint8)
    images[0, ..., 0] = 250  # frame 0: channel 0 of the client's array
    images[1, ..., 2] = 250  # frame 1: channel 2
    goals = np.array([[3.0, 0.5], [5.0, -0.5]])
    first = nav.post("/pointgoal_step", **step_request(images, goals)).json()
    assert [img.shape for img, _, _ in seen] == [(H, W, 3)] * 2
    assert seen[0][0][..., 0].mean() > 200 and seen[0][0][..., 2].mean() < 50
    assert seen[1][0][..., 2].mean() > 200 and seen[1][0][..., 0].mean() < 50
    np.testing.assert_allclose([g for _, g, _ in seen], goals)
    assert seen[0][2] is None and seen[1][2] is None  # a fresh episode has no previous path

    seen.clear()
    nav.post("/pointgoal_step", **step_request(images, goals))
    for b in range(2):  # temporal consistency: each env gets its own last selected path
        np.testing.assert_allclose(seen[b][2], np.asarray(first["trajectory"][b])[:, :2])

    assert nav.post("/navigator_reset_env", json={"env_id": 1}).json() == {"algo": "canonnav"}
    seen.clear()
    nav.post("/pointgoal_step", **step_request(images, goals))
    assert seen[0][2] is not None and seen[1][2] is None

    seen.clear()
    odometry = json.dumps({"dx": [0.5, 0.0], "dy": [0.0, 0.0], "dyaw": [0.0, 0.0]})
    last = nav.app.state.navdp.session.previous[0].copy()
    nav.post("/pointgoal_step", **step_request(images, goals, odometry=odometry))
    np.testing.assert_allclose(seen[0][2], last - [0.5, 0.0])  # moved into the new robot frame

    reset(nav, 2)
    seen.clear()
    nav.post("/pointgoal_step", **step_request(images, goals))
    assert seen[0][2] is None and seen[1][2] is None


def test_reset_pose_and_seed(nav: TestClient) -> None:
    reset(nav, 1, pitch_deg=12.0, height_m=0.8, seed=7)
    session = nav.app.state.navdp.session
    assert (session.camera.pitch_deg, session.camera.height_m) == (12.0, 0.8)
    goals = np.array([[3.0, 0.0]])
    a = nav.post("/pointgoal_step", **step_request(frames(1), goals)).json()
    reset(nav, 1, pitch_deg=12.0, height_m=0.8, seed=7)
    b = nav.post("/pointgoal_step", **step_request(frames(1), goals)).json()
    assert a == b  # the episode seed makes it reproducible
    reset(nav, 1, pitch_deg=12.0, height_m=0.8, roll_deg=6.0, yaw_deg=-4.0, x_m=0.2, y_m=0.05, seed=7)
    cam = nav.app.state.navdp.session.camera
    assert (cam.roll_deg, cam.yaw_deg, cam.x_m, cam.y_m) == (6.0, -4.0, 0.2, 0.05)
    c = nav.post("/pointgoal_step", **step_request(frames(1), goals)).json()
    assert c != a  # the mount is used, not dropped
    reset(nav, 1)
    assert (nav.app.state.navdp.session.camera.roll_deg, nav.app.state.navdp.session.camera.yaw_deg) == (0.0, 0.0)


@pytest.mark.parametrize(("body", "field"), [
    ({"intrinsic": [[220.0, 0.0], [0.0, 220.0, 119.5], [0, 0, 1]], "batch_size": 1}, "intrinsic"),
    ({"intrinsic": [[220.0, 3.0, 159.5], [0.0, 220.0, 119.5], [0, 0, 1]], "batch_size": 1}, "intrinsic"),
    ({"intrinsic": [[-220.0, 0.0, 159.5], [0.0, 220.0, 119.5], [0, 0, 1]], "batch_size": 1}, "intrinsic"),
    ({"intrinsic": INTRINSIC.tolist(), "batch_size": 0}, "batch_size"),
    ({"intrinsic": INTRINSIC.tolist(), "batch_size": "two"}, "batch_size"),
    ({"intrinsic": INTRINSIC.tolist(), "batch_size": 1, "pitch_deg": 85}, "pitch_deg"),
    ({"intrinsic": INTRINSIC.tolist(), "batch_size": 1, "height_m": -1}, "height_m"),
    ({"intrinsic": INTRINSIC.tolist(), "batch_size": 1, "roll_deg": 50}, "roll_deg"),
    ({"intrinsic": INTRINSIC.tolist(), "batch_size": 1, "yaw_deg": "left"}, "yaw_deg"),
    ({"intrinsic": INTRINSIC.tolist(), "batch_size": 1, "x_m": 12}, "x_m"),
    ({"batch_size": 1}, "intrinsic"),
])
def test_bad_reset(nav: TestClient, body: dict, field: str) -> None:
    r = nav.post("/navigator_reset", json=body)
    assert r.status_code == 422 and r.json()["field"] == field, r.text


def test_protocol_errors(nav: TestClient) -> None:
    goals = np.array([[3.0, 0.0], [2.0, 0.0]])
    r = nav.post("/pointgoal_step", **step_request(frames(2), goals))
    assert r.status_code == 409 and r.json()["error"] == "navdp_not_reset"
    assert nav.post("/navigator_reset_env", json={"env_id": 0}).status_code == 409
    reset(nav, 2)
    assert nav.post("/navigator_reset_env", json={"env_id": 2}).json()["field"] == "env_id"
    assert nav.post("/navigator_reset_env", json={"env_id": "a"}).json()["field"] == "env_id"
    assert nav.post("/navigator_reset_env", content=b"{", headers={"content-type": "application/json"}
                    ).json()["error"] == "malformed_json"
    # wrong batch geometry: 239 rows do not split into 2 frames; 100 px wide frames do not fit the intrinsics
    r = nav.post("/pointgoal_step", **step_request(frames(1)[:, :239], goals))
    assert r.status_code == 422 and r.json()["field"] == "image", r.text
    r = nav.post("/pointgoal_step", **step_request(frames(2)[:, :, :100], goals))  # cx 159.5 outside 100 px
    assert r.status_code == 422 and r.json()["field"] == "intrinsic", r.text
    r = nav.post("/pointgoal_step", **step_request(frames(2), goals[:1]))  # one goal for two frames
    assert r.status_code == 422 and r.json()["field"] == "goal_data", r.text
    for bad in ("{", '{"goal_x": [1, 2]}', '{"goal_x": ["a", 1], "goal_y": [0, 0]}',
                '{"goal_x": [NaN, 1], "goal_y": [0, 0]}'):
        req = step_request(frames(2), goals)
        req["data"]["goal_data"] = bad
        r = nav.post("/pointgoal_step", **req)
        assert r.status_code == 422 and r.json()["field"] == "goal_data", (bad, r.text)
    req = step_request(frames(2), goals, odometry='{"dx": [0], "dy": [0], "dyaw": [0]}')
    assert nav.post("/pointgoal_step", **req).json()["field"] == "odometry"
    req = step_request(frames(2), goals)
    del req["files"]["image"]
    assert nav.post("/pointgoal_step", **req).json() == {"error": "missing_field", "detail": "image: Field required",
                                                         "field": "image", "fields": ["image"]}
    req = step_request(frames(2), goals)
    del req["files"]["depth"]  # depth is ignored, so it may be left out
    assert nav.post("/pointgoal_step", **req).status_code == 200


def test_service_knows_nothing_of_navdp() -> None:
    """The adapter's state is its own (app.state.navdp): the generic Service neither holds nor imports it."""
    assert "navdp" not in Path(service.__file__).read_text().lower()
    assert "navdp" not in {f.name for f in dataclasses.fields(service.Service)}


def test_navdp_state_is_per_app(default_planner) -> None:
    settings = Settings()
    with TestClient(create_app(settings, planner=default_planner)) as a, \
            TestClient(create_app(settings, planner=default_planner)) as b:
        reset(a, 1)
        assert isinstance(a.app.state.navdp, navdp.NavdpState) and a.app.state.navdp.session.batch_size == 1
        assert b.app.state.navdp.session is None
        assert b.post("/navigator_reset_env", json={"env_id": 0}).status_code == 409


class GoalRejectingPlanner:
    """The real planner, but plan() raises the runtime's InputError for the goal (a message not naming it first)."""

    def __init__(self, planner) -> None:
        self._planner = planner

    def __getattr__(self, name: str):
        return getattr(self._planner, name)

    def plan(self, *args, **kwargs):
        raise InputError("goal_xy", "this goal cannot be planned")


def test_step_maps_runtime_fields_to_navdp_fields(default_planner) -> None:
    with TestClient(create_app(Settings(), planner=GoalRejectingPlanner(default_planner))) as c:
        reset(c, 1)
        r = c.post("/pointgoal_step", **step_request(frames(1), np.array([[3.0, 0.0]])))
    assert r.status_code == 422, r.text
    assert (r.json()["error"], r.json()["field"]) == ("invalid_field", "goal_data")
