"""Camera frames as the sensor produced them, one decoder for the CLI and the service (issue 12, items 5-6):
EXIF orientation is ignored and a truncated file is refused by both."""

from __future__ import annotations

import json
import struct
from pathlib import Path

import cv2
import numpy as np
import pytest

from canonnav.cli import main
from canonnav.runtime import InputError
from canonnav.runtime.imagefile import decode_frame, read_frame

ROOT = Path(__file__).resolve().parents[2]
IMAGE, CAMERA = ROOT / "examples" / "outdoor_path.png", ROOT / "examples" / "outdoor_path.json"


def with_exif_orientation(jpeg: bytes, orientation: int) -> bytes:
    """The JPEG with an APP1 Exif segment right after SOI holding one IFD0 entry: Orientation (0x0112)."""
    tiff = b"II*\x00" + struct.pack("<I", 8) + struct.pack("<H", 1)
    tiff += struct.pack("<HHIHH", 0x0112, 3, 1, orientation, 0) + struct.pack("<I", 0)
    payload = b"Exif\x00\x00" + tiff
    return jpeg[:2] + b"\xff\xe1" + struct.pack(">H", len(payload) + 2) + payload + jpeg[2:]


@pytest.fixture(scope="module")
def jpeg() -> bytes:
    ok, buf = cv2.imencode(".jpg", cv2.imread(str(IMAGE)), [cv2.IMWRITE_JPEG_QUALITY, 95])
    assert ok
    return buf.tobytes()


@pytest.mark.parametrize("orientation", [3, 6, 8])
def test_exif_orientation_is_ignored(jpeg, orientation):
    tagged = with_exif_orientation(jpeg, orientation)
    rotated = cv2.imdecode(np.frombuffer(tagged, np.uint8), cv2.IMREAD_COLOR)  # OpenCV's default applies it
    plain = decode_frame(jpeg)
    assert rotated.shape[:2] != plain.shape[:2] or not np.array_equal(rotated[..., ::-1], plain)  # the tag is real
    assert np.array_equal(decode_frame(tagged), plain)  # ...and ignored: the sensor's layout


def test_truncated_files_are_refused(jpeg, tmp_path):
    bad = tmp_path / "truncated.jpg"
    bad.write_bytes(jpeg[: int(len(jpeg) * 0.9)])
    assert cv2.imread(str(bad)) is not None  # imread would have planned on grey rows
    with pytest.raises(InputError, match="truncated") as info:
        read_frame(bad)
    assert info.value.field == "image" and str(bad) in str(info.value)
    with pytest.raises(InputError, match="empty"):
        decode_frame(b"")


def test_cli_refuses_a_truncated_jpeg_and_plans_a_tagged_one_as_the_sensor_saw_it(jpeg, tmp_path, capsys):
    bad = tmp_path / "truncated.jpg"
    bad.write_bytes(jpeg[: int(len(jpeg) * 0.9)])
    assert main(["plan", "--image", str(bad), "--camera", str(CAMERA)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("canonnav: error: --image") and "truncated" in err and len(err.splitlines()) == 1
    plain, tagged = tmp_path / "plain.jpg", tmp_path / "tagged.jpg"
    plain.write_bytes(jpeg)
    tagged.write_bytes(with_exif_orientation(jpeg, 3))
    paths = []
    for image in (plain, tagged):
        assert main(["plan", "--image", str(image), "--camera", str(CAMERA), "--seed", "0", "--json"]) == 0
        paths.append(json.loads(capsys.readouterr().out)["path"])
    assert paths[0] == paths[1]


def test_service_refuses_the_same_truncated_file_and_ignores_orientation(jpeg, default_planner):
    from fastapi.testclient import TestClient

    from canonnav.server.app import create_app
    from canonnav.server.settings import Settings

    c = json.loads(CAMERA.read_text())
    form = {k: str(c[k]) for k in ("fx", "fy", "cx", "cy", "pitch_deg", "height_m")}
    form.update(goal_x=str(c["goal"][0]), goal_y=str(c["goal"][1]), seed="0", include_candidates="false")
    with TestClient(create_app(Settings(trusted_hosts=["testserver"]), planner=default_planner)) as client:
        r = client.post("/v1/plan", data=form, files={"image": ("t.jpg", jpeg[: int(len(jpeg) * 0.9)], "image/jpeg")})
        assert r.status_code == 400 and r.json()["field"] == "image" and "truncated" in r.json()["detail"]
        paths = [client.post("/v1/plan", data=form, files={"image": ("f.jpg", body, "image/jpeg")}).json()["path"]
                 for body in (jpeg, with_exif_orientation(jpeg, 3), with_exif_orientation(jpeg, 6))]
    assert paths[0] == paths[1] == paths[2]
