"""Camera files (``runtime.camera_file``): every field read, every missing field named, errors naming field and file."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import pytest

from canonnav.runtime import Camera, InputError
from canonnav.runtime.camera_file import (
    REQUIRED_KEYS,
    MissingCameraFields,
    camera_from_dict,
    goal_from_dict,
    load_camera_file,
    read_camera_file,
)

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
FISHEYE = {"fx": 193.0, "fy": 192.5, "cx": 319.5, "cy": 239.5, "pitch_deg": 18.0, "height_m": 0.5,
           "camera_model": "fisheye", "dist": [0.02, -0.01, 0.003, -0.001], "image_size": [640, 480],
           "roll_deg": 8.0, "yaw_deg": -12.5, "x_m": 0.3, "y_m": -0.1, "goal": [5.8, 3.0], "description": "ignored"}


def test_fisheye_with_roll_yaw_and_mount_round_trips(tmp_path: Path) -> None:
    path = tmp_path / "cam.json"
    path.write_text(json.dumps(FISHEYE))
    camera, goal = load_camera_file(path)
    want = Camera(193.0, 192.5, 319.5, 239.5, 18.0, 0.5, dist=(0.02, -0.01, 0.003, -0.001), image_size=(640, 480),
                  roll_deg=8.0, yaw_deg=-12.5, x_m=0.3, y_m=-0.1, camera_model="fisheye")
    assert camera == want and goal == (5.8, 3.0)
    # the camera written back as a file (every dataclass field) reads as the same camera
    back = {k: list(v) if isinstance(v, tuple) else v for k, v in dataclasses.asdict(camera).items()}
    path.write_text(json.dumps(back))
    assert load_camera_file(path) == (camera, None)


def test_every_example_reads_with_its_lens_and_mount() -> None:
    fisheye, _ = load_camera_file(EXAMPLES / "rolled_fisheye.json")
    assert fisheye.fisheye and fisheye.roll_deg == 8.0 and len(fisheye.dist) == 4
    for path in EXAMPLES.glob("*.json"):
        camera, goal = load_camera_file(path)
        assert goal is not None and camera.image_size == (640, 480), path


def test_every_missing_field_is_named_at_once(tmp_path: Path) -> None:
    with pytest.raises(MissingCameraFields) as info:
        camera_from_dict({})
    assert info.value.fields == REQUIRED_KEYS and info.value.field == "fx"
    assert all(k in str(info.value) for k in REQUIRED_KEYS) and "hfov_deg" in str(info.value)
    path = tmp_path / "cam.json"
    path.write_text(json.dumps({"fx": 300, "cx": 319.5, "cy": 239.5, "pitch": 10, "height_m": None}))
    with pytest.raises(MissingCameraFields) as info:
        load_camera_file(path)
    assert info.value.fields == ("fy", "pitch_deg", "height_m")
    assert str(path) in str(info.value) and "unknown keys pitch" in str(info.value)
    assert isinstance(info.value, InputError)  # a ValueError too, for callers that catch those


@pytest.mark.parametrize(("field", "value"), [("fx", -1.0), ("dist", [0.1, 0.2]), ("roll_deg", 60.0),
                                              ("camera_model", "orthographic"), ("x_m", "ahead"),
                                              ("image_size", [640]), ("image_size", "640x480"), ("goal", [1.0])])
def test_a_bad_value_names_its_field_and_the_file(tmp_path: Path, field: str, value: object) -> None:
    path = tmp_path / "cam.json"
    path.write_text(json.dumps({**FISHEYE, "camera_model": "pinhole", "dist": None, field: value}))
    with pytest.raises(InputError) as info:
        load_camera_file(path)
    assert info.value.field == field and str(info.value).startswith(f"{path}: ")


@pytest.mark.parametrize(("text", "why"), [("{not json", "not valid JSON"), ("[1, 2]", "expected a JSON object")])
def test_an_unreadable_file_names_itself(tmp_path: Path, text: str, why: str) -> None:
    path = tmp_path / "cam.json"
    path.write_text(text)
    with pytest.raises(InputError, match=why) as info:
        read_camera_file(path)
    assert info.value.field == "camera_file" and str(path) in str(info.value)
    with pytest.raises(InputError) as info:
        read_camera_file(tmp_path / "absent.json")
    assert info.value.field == "camera_file" and "absent.json" in str(info.value)


def test_hfov_stands_for_the_intrinsics() -> None:
    base = {"pitch_deg": 12.0, "height_m": 0.6, "roll_deg": 3.0, "dist": [0.01, 0.0, 0.0, 0.0, 0.0]}
    camera = camera_from_dict({**base, "hfov_deg": 80.0}, frame_size=(640, 480))
    pinhole = Camera.from_hfov(640, 480, 80.0, 12.0, 0.6)
    assert (camera.fx, camera.fy, camera.cx, camera.cy, camera.image_size) == \
        (pinhole.fx, pinhole.fy, pinhole.cx, pinhole.cy, (640, 480))
    assert camera.roll_deg == 3.0 and camera.dist == (0.01, 0.0, 0.0, 0.0, 0.0)
    sized = camera_from_dict({**base, "hfov_deg": 80.0, "image_size": [320, 240]}, frame_size=(640, 480))
    assert sized.image_size == (320, 240) and sized.fx == pytest.approx(pinhole.fx / 2)  # the file's size wins
    for bad, why in [({"fx": 300.0}, "both given"), ({"camera_model": "fisheye", "dist": [0, 0, 0, 0]}, "pinhole"),
                     ({"hfov_deg": 180.0}, "(0, 180)")]:
        with pytest.raises(InputError, match=why) as info:
            camera_from_dict({**base, "hfov_deg": 80.0, **bad}, frame_size=(640, 480), source="cam.json")
        assert info.value.field == "hfov_deg" and str(info.value).startswith("cam.json: ")
    with pytest.raises(InputError, match="needs the image size") as info:
        camera_from_dict({**base, "hfov_deg": 80.0})
    assert info.value.field == "hfov_deg"
    with pytest.raises(InputError, match="from hfov_deg") as info:  # a computed fx out of range blames hfov
        camera_from_dict({**base, "hfov_deg": 1e-9}, frame_size=(640, 480))
    assert info.value.field == "hfov_deg"


def test_goal_is_optional_and_checked() -> None:
    assert goal_from_dict({}) is None and goal_from_dict({"goal": [8, 0.5]}) == (8.0, 0.5)
    with pytest.raises(InputError, match="goal must be") as info:
        goal_from_dict({"goal": "ahead"})
    assert info.value.field == "goal"
