"""The load test's scene: ``--image`` / ``--camera`` / ``--goal``, the clone's example by default, and a refusal
(status 2, one line) where an installed package has no examples/ and no image is given."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
from fastapi.testclient import TestClient

from canonnav.runtime import CliError
from canonnav.server import loadtest

ROOT = Path(__file__).resolve().parents[2]
EXAMPLE = ROOT / "examples" / "outdoor_path.png"


@pytest.fixture
def installed(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> Path:
    """As after ``pip install ".[server]"``: the module lives in site-packages, without examples/ beside it;
    the working directory is an empty one (returned)."""
    package = tmp_path / "site-packages" / "canonnav"
    (package / "server").mkdir(parents=True)
    monkeypatch.setattr(loadtest, "__file__", str(package / "server" / "loadtest.py"))
    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)
    return work


def test_default_is_the_example_beside_the_package() -> None:
    scene = loadtest.load_scene(None, None, None)
    example = json.loads(EXAMPLE.with_suffix(".json").read_text())
    assert scene.path == EXAMPLE and scene.camera_path == EXAMPLE.with_suffix(".json")
    assert scene.image == EXAMPLE.read_bytes() and scene.part == ("scene.png", "image/png")
    assert scene.goal == tuple(example["goal"]) and scene.camera.image_size == (640, 480)
    assert scene.form["fx"] == str(example["fx"]) and "dist" not in scene.form  # the example has dist null


def test_installed_package_run_from_the_clone_finds_the_example(installed: Path,
                                                                monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(ROOT)
    assert loadtest.load_scene(None, None, None).path == Path.cwd() / "examples" / "outdoor_path.png"


def test_installed_package_elsewhere_refuses_in_one_line(installed: Path, capsys: pytest.CaptureFixture[str],
                                                         monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(loadtest, "measure", lambda args, scene: pytest.fail("measured without a scene"))
    assert loadtest.main(["--duration", "1"]) == 2
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("canonnav: error: no --image given"), captured.err
    assert "--image FILE --camera FILE" in lines[0] and not captured.out


def test_image_camera_and_goal_options(tmp_path: Path, client: TestClient, monkeypatch: pytest.MonkeyPatch,
                                       capsys: pytest.CaptureFixture[str]) -> None:
    """A JPEG with its own camera (distortion included) plans through the service as the load test posts it."""
    jpeg = tmp_path / "frame.jpg"
    cv2.imwrite(str(jpeg), cv2.imread(str(EXAMPLE)))
    camera = {**json.loads(EXAMPLE.with_suffix(".json").read_text()), "dist": [-0.1, 0.01, 0, 0, 0]}
    (tmp_path / "cam.json").write_text(json.dumps(camera))
    scene = loadtest.load_scene(jpeg, tmp_path / "cam.json", [5.0, -1.0])
    assert scene.part == ("scene.jpg", "image/jpeg") and scene.goal == (5.0, -1.0)
    assert json.loads(scene.form["dist"]) == camera["dist"] and scene.camera.dist is not None
    assert (scene.form["goal_x"], scene.form["goal_y"]) == ("5.0", "-1.0")
    r = loadtest.post(client, scene)
    assert r.status_code == 200, r.text
    np.testing.assert_allclose(r.json()["path"], loadtest.post(client, scene).json()["path"])  # seed 0
    # main names the image it measures on its first line, and puts it in the report
    monkeypatch.setattr(loadtest, "measure", lambda args, scene: {"scene": scene.describe()})
    assert loadtest.main(["--image", str(jpeg), "--camera", str(tmp_path / "cam.json"),
                          "--json", str(tmp_path / "r.json")]) == 0
    first = capsys.readouterr().out.splitlines()[0]
    assert first.startswith(f"scene: {jpeg} (640x480, ") and "camera" in first, first
    assert json.loads((tmp_path / "r.json").read_text())["scene"]["image"] == str(jpeg)


@pytest.mark.parametrize(("make", "message"), [
    (lambda d: d / "missing.png", "--image"),
    (lambda d: (d / "notes.png").write_text("not an image") and d / "notes.png", "not a PNG or JPEG"),
    (lambda d: (d / "alone.png").write_bytes(EXAMPLE.read_bytes()) and d / "alone.png", "--camera"),
], ids=["missing", "not-an-image", "no-camera"])
def test_bad_scene_is_a_cli_error(tmp_path: Path, make, message: str) -> None:
    with pytest.raises(CliError, match=message) as caught:
        loadtest.load_scene(make(tmp_path), None, None)
    assert "\n" not in str(caught.value)


def test_camera_without_a_goal_or_a_field(tmp_path: Path) -> None:
    camera = json.loads(EXAMPLE.with_suffix(".json").read_text())
    del camera["goal"], camera["height_m"]
    (tmp_path / "cam.json").write_text(json.dumps(camera))
    with pytest.raises(CliError, match="missing height_m goal"):
        loadtest.load_scene(EXAMPLE, tmp_path / "cam.json", None)
    camera["height_m"] = -1
    (tmp_path / "cam.json").write_text(json.dumps(camera))
    with pytest.raises(CliError, match="height_m"):
        loadtest.load_scene(EXAMPLE, tmp_path / "cam.json", [8, 0])
