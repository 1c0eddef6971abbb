"""Every class of bad request gets a 4xx ``{error, detail, field, fields}``: nothing a client sends yields a 500."""

from __future__ import annotations

import struct
import zlib
from types import SimpleNamespace

import cv2
import numpy as np
import pytest
from fastapi.testclient import TestClient

from canonnav.runtime import InputError
from canonnav.runtime.camera import MAX_HEIGHT_M, MIN_HEIGHT_M
from canonnav.server import imaging
from canonnav.server.app import create_app
from canonnav.server.errors import ApiError
from canonnav.server.navdp import STEP_FIELDS
from canonnav.server.routes import PLAN_FIELDS
from canonnav.server.service import input_error, plan_or_422
from canonnav.server.settings import Settings


def png_header(width: int, height: int) -> bytes:
    """A PNG that is only a signature and an IHDR chunk claiming width x height (a decompression bomb's head)."""
    ihdr = struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)
    chunk = struct.pack(">I", len(ihdr)) + b"IHDR" + ihdr + struct.pack(">I", zlib.crc32(b"IHDR" + ihdr))
    return imaging.PNG_SIGNATURE + chunk + b"\x00" * 64


def jpeg_header(width: int, height: int) -> bytes:
    """SOI, an APP0 segment, a baseline SOF0 claiming width x height, then junk."""
    app0 = b"\xff\xe0" + struct.pack(">H", 16) + b"JFIF\x00\x01\x01\x00\x00\x01\x00\x01\x00\x00"
    sof = b"\xff\xc0" + struct.pack(">HBHHB", 17, 8, height, width, 3) + b"\x01\x22\x00\x02\x11\x01\x03\x11\x01"
    return b"\xff\xd8" + app0 + sof + b"\x00" * 64


def assert_error(r, status: int, error: str, field: str | None) -> dict:
    assert r.status_code == status, r.text
    body = r.json()
    assert set(body) == {"error", "detail", "field", "fields"}
    assert (body["error"], body["field"]) == (error, field), body
    assert body["fields"][:1] == ([] if field is None else [field]), body  # field is the first of fields
    assert body["detail"]
    return body


# (form overrides, expected status, error code, field)
FIELD_CASES = [
    ({"fx": "abc"}, 422, "invalid_field", "fx"),
    ({"fy": ""}, 422, "missing_field", "fy"),  # an empty form value counts as missing
    ({"cx": "nan"}, 422, "invalid_field", "cx"),
    ({"height_m": "inf"}, 422, "invalid_field", "height_m"),
    ({"goal_x": "-Infinity"}, 422, "invalid_field", "goal_x"),
    ({"fx": "0"}, 422, "invalid_field", "fx"),
    ({"pitch_deg": "85"}, 422, "invalid_field", "pitch_deg"),
    ({"height_m": "-0.5"}, 422, "invalid_field", "height_m"),
    ({"height_m": "1e-300"}, 422, "invalid_field", "height_m"),  # r / h would overflow float32
    ({"cx": "700"}, 422, "invalid_field", "cx"),  # the image is 640 wide
    ({"cy": "-1"}, 422, "invalid_field", "cy"),
    ({"goal_y": "1e9"}, 422, "invalid_field", "goal_y"),
    ({"seed": "-1"}, 422, "invalid_field", "seed"),
    ({"seed": "1.5"}, 422, "invalid_field", "seed"),
    ({"include_candidates": "maybe"}, 422, "invalid_field", "include_candidates"),
    ({"dist": "[0.1, 0.2"}, 422, "invalid_field", "dist"),
    ({"dist": "[0.1, 0.2, 0.0]"}, 422, "invalid_field", "dist"),  # 3 coefficients: runtime rejects the length
    ({"dist": '["a", 0, 0, 0]'}, 422, "invalid_field", "dist"),
    ({"dist": "[NaN, 0, 0, 0]"}, 422, "invalid_field", "dist"),
    ({"dist": "[1e999, 0, 0, 0]"}, 422, "invalid_field", "dist"),
    ({"dist": "[" * 1000 + "]" * 1000}, 422, "invalid_field", "dist"),
    ({"previous_path": "[[1, 2], [3, 4]]"}, 422, "invalid_field", "previous_path"),  # not (16, 2)
    ({"previous_path": '{"x": 1}'}, 422, "invalid_field", "previous_path"),
    ({"previous_path": "[[1, 2, 3]]"}, 422, "invalid_field", "previous_path"),
]


@pytest.mark.parametrize(("override", "status", "error", "field"), FIELD_CASES,
                         ids=[next(iter(c[0])) + "=" + next(iter(c[0].values()))[:12] for c in FIELD_CASES])
def test_bad_fields(client: TestClient, example_png: bytes, example_form: dict[str, str], override: dict,
                    status: int, error: str, field: str) -> None:
    r = client.post("/v1/plan", files={"image": ("a.png", example_png, "image/png")},
                    data={**example_form, **override})
    assert_error(r, status, error, field)


@pytest.mark.parametrize("missing", ["fx", "pitch_deg", "height_m", "goal_y"])
def test_missing_field(client: TestClient, example_png: bytes, example_form: dict[str, str], missing: str) -> None:
    form = {k: v for k, v in example_form.items() if k != missing}
    r = client.post("/v1/plan", files={"image": ("a.png", example_png, "image/png")}, data=form)
    assert_error(r, 422, "missing_field", missing)


@pytest.mark.parametrize("path", ["/v1/plan", "/v1/canonicalize"])
def test_every_missing_field_is_named(client: TestClient, example_png: bytes, example_form: dict[str, str],
                                      path: str) -> None:
    """A form missing several fields names them all: ``field`` the first (as with one), ``fields`` and the
    detail every one, in the form's order."""
    missing = ["fx", "height_m"] + (["goal_x"] if path == "/v1/plan" else [])
    form = {k: v for k, v in example_form.items() if k not in missing}
    r = client.post(path, files={"image": ("a.png", example_png, "image/png")}, data=form)
    body = assert_error(r, 422, "missing_field", "fx")
    assert body["fields"] == missing
    assert body["detail"] == f"{', '.join(missing)}: Field required"
    r = client.post(path, files={"image": ("a.png", example_png, "image/png")}, data={**form, "fy": "abc"})
    body = assert_error(r, 422, "missing_field", "fx")  # the form's order: fx (missing) before fy (invalid)
    assert body["fields"] == ["fx", "fy", *missing[1:]]
    assert body["detail"].startswith(f"{', '.join(missing)}: Field required; fy: ") and "'abc'" in body["detail"]


def test_every_missing_field_is_named_in_json(client: TestClient) -> None:
    """The NavDP resets' JSON bodies too: a missing intrinsic and a bad batch_size are both named."""
    r = client.post("/navigator_reset", json={"batch_size": "two", "height_m": -1})
    body = assert_error(r, 422, "missing_field", "intrinsic")
    assert body["fields"] == ["intrinsic", "batch_size", "height_m"]
    assert body["detail"].startswith("intrinsic: Field required; batch_size: ") and "height_m: " in body["detail"]
    r = client.post("/navigator_reset", json={"intrinsic": [[1e9, 0, 1], [0, 1e9, 1], [0, 0, 1]]})
    body = assert_error(r, 422, "invalid_field", "intrinsic")  # two bad entries of one field: named once
    assert body["fields"] == ["intrinsic"] and "intrinsic.0.0" in body["detail"] and "intrinsic.1.1" in body["detail"]
    assert_error(client.post("/navigator_reset_env", json={}), 422, "missing_field", "env_id")


def test_missing_image(client: TestClient, example_form: dict[str, str]) -> None:
    r = client.post("/v1/plan", data=example_form, files={"other": ("x.bin", b"123", "application/octet-stream")})
    assert_error(r, 422, "missing_field", "image")
    r = client.post("/v1/plan", data={**example_form, "image": "not a file"},
                    files={"other": ("x.bin", b"1", "application/octet-stream")})
    assert_error(r, 422, "invalid_field", "image")
    r = client.post("/v1/plan", files={"image": ("a.png", b"", "image/png")}, data=example_form)
    assert_error(r, 422, "missing_field", "image")


UNDECODABLE = {  # headers claim the example's 640x480, so the camera checks pass and decoding is what fails
    "truncated PNG header": imaging.PNG_SIGNATURE + b"\x00" * 4,
    "PNG header without image data": png_header(640, 480),
    "JPEG header without scan data": jpeg_header(640, 480),
    "JPEG without a frame": b"\xff\xd8\xff\xd9",
    "JPEG with garbage after SOI": b"\xff\xd8\x00\x00garbage",
    "PNG of width 0": png_header(0, 480),
}


@pytest.mark.parametrize("payload", UNDECODABLE.values(), ids=UNDECODABLE.keys())
def test_undecodable_image(client: TestClient, example_form: dict[str, str], payload: bytes) -> None:
    r = client.post("/v1/plan", files={"image": ("a.png", payload, "image/png")}, data=example_form)
    assert_error(r, 400, "undecodable_image", "image")


def test_wrong_content_types(client: TestClient, example_png: bytes, example_form: dict[str, str]) -> None:
    assert_error(client.post("/v1/plan", json=example_form), 415, "unsupported_media_type", None)
    assert_error(client.post("/v1/plan", content=b"fx=1", headers={"content-type": "text/plain"}),
                 415, "unsupported_media_type", None)
    r = client.post("/v1/plan", files={"image": ("a.txt", example_png, "text/plain")}, data=example_form)
    assert_error(r, 415, "unsupported_media_type", "image")
    gif = b"GIF89a" + b"\x00" * 32
    r = client.post("/v1/plan", files={"image": ("a.gif", gif, "image/png")}, data=example_form)
    assert_error(r, 415, "unsupported_media_type", "image")
    bmp = cv2.imencode(".bmp", np.zeros((8, 8, 3), np.uint8))[1].tobytes()  # OpenCV reads it; we do not
    r = client.post("/v1/plan", files={"image": ("a.bmp", bmp, "application/octet-stream")}, data=example_form)
    assert_error(r, 415, "unsupported_media_type", "image")
    assert_error(client.post("/navigator_reset", data={"batch_size": "1"}), 415, "unsupported_media_type", None)


@pytest.mark.parametrize("header", [png_header(100_000, 100_000), jpeg_header(65_000, 65_000)], ids=["png", "jpeg"])
def test_pixel_bomb_refused_before_decode(client: TestClient, example_form: dict[str, str], header: bytes,
                                          monkeypatch: pytest.MonkeyPatch) -> None:
    def no_decode(*args: object, **kwargs: object) -> None:
        raise AssertionError("the decoder was called on an image over the pixel limit")

    monkeypatch.setattr(imaging, "decode_frame", no_decode)
    r = client.post("/v1/plan", files={"image": ("bomb.png", header, "image/png")}, data=example_form)
    body = assert_error(r, 413, "image_too_large", "image")
    assert "pixels" in body["detail"]


def test_header_sizes_match_opencv(example_png: bytes) -> None:
    bgr = cv2.imdecode(np.frombuffer(example_png, np.uint8), cv2.IMREAD_COLOR)[:37, :53]
    for ext in (".png", ".jpg"):
        data = cv2.imencode(ext, bgr, [cv2.IMWRITE_JPEG_PROGRESSIVE, 1] if ext == ".jpg" else [])[1].tobytes()
        header = imaging.read_header(data)
        assert (header.width, header.height) == (53, 37)


def test_upload_over_size_limit(default_planner, example_png: bytes, example_form: dict[str, str]) -> None:
    settings = Settings(max_upload_bytes=len(example_png) // 2)
    with TestClient(create_app(settings, planner=default_planner)) as c:
        r = c.post("/v1/plan", files={"image": ("a.png", example_png, "image/png")}, data=example_form)
        assert_error(r, 413, "payload_too_large", None)

        def chunks():  # no Content-Length: refused while streaming
            for _ in range(4):
                yield b"x" * (len(example_png) // 4 + 1)

        r = c.post("/v1/plan", content=chunks(), headers={"content-type": "multipart/form-data; boundary=b"})
        assert_error(r, 413, "payload_too_large", None)
        r = c.post("/v1/plan", content=b"x", headers={"content-type": "multipart/form-data; boundary=b",
                                                      "content-length": "abc"})
        assert r.status_code == 400


def test_malformed_multipart(client: TestClient) -> None:
    r = client.post("/v1/plan", content=b"--b\r\nContent-Disposition: form-data\r\n\r\nxx",
                    headers={"content-type": "multipart/form-data; boundary=b"})
    assert 400 <= r.status_code < 500
    r = client.post("/v1/plan", content=b"xx", headers={"content-type": "multipart/form-data"})  # no boundary
    assert 400 <= r.status_code < 500


def test_not_found_and_method(client: TestClient) -> None:
    assert_error(client.get("/v2/plan"), 404, "not_found", None)
    assert_error(client.get("/v1/plan"), 405, "method_not_allowed", None)


def test_auth(default_planner, example_png: bytes, example_form: dict[str, str]) -> None:
    with TestClient(create_app(Settings(api_token="s3cret"), planner=default_planner)) as c:
        assert c.get("/healthz").status_code == 200  # liveness stays open
        for path in ("/readyz", "/v1/model", "/metrics", "/openapi.json"):
            r = c.get(path)
            assert_error(r, 401, "unauthorized", None)
            assert r.headers["www-authenticate"] == "Bearer"
        assert c.get("/readyz", headers={"Authorization": "Bearer wrong"}).status_code == 401
        assert c.get("/readyz", headers={"Authorization": "Basic s3cret"}).status_code == 401
        good = {"Authorization": "Bearer s3cret"}
        assert c.get("/readyz", headers=good).status_code == 200
        files = {"image": ("a.png", example_png, "image/png")}
        assert_error(c.post("/v1/plan", files=files, data=example_form), 401, "unauthorized", None)
        assert c.post("/v1/plan", files=files, data=example_form, headers=good).status_code == 200
        assert_error(c.post("/navigator_reset", json={}), 401, "unauthorized", None)
        assert 'status="401"' in c.get("/metrics", headers=good).text


def test_unplannable_inputs_are_422_not_500() -> None:
    """A plan with non-finite numbers, or a plain runtime ValueError (no field), is the input's fault."""
    nan = np.full((3, 2), np.nan)
    plan = SimpleNamespace(path=nan, candidates=nan, traversability=nan, scores=nan, reach_points=nan,
                           sor_mean=nan, sor_std=nan, s_goal=nan, s_disp=nan, s_temp=nan)
    with pytest.raises(ApiError) as caught:
        plan_or_422(SimpleNamespace(plan=lambda *a, **k: plan), PLAN_FIELDS)
    assert (caught.value.status, caught.value.error, caught.value.field) == (422, "unplannable", None)

    def deep(*args: object, **kwargs: object) -> None:
        raise ValueError("paths must be finite, got NaN or inf")

    with pytest.raises(ApiError) as caught:
        plan_or_422(SimpleNamespace(plan=deep), PLAN_FIELDS)
    assert (caught.value.status, caught.value.error, caught.value.field) == (422, "unplannable", None)

    def worded(*args: object, **kwargs: object) -> None:  # starts with a field's name, but carries no field
        raise ValueError("height_m must be > 0, got 0")

    with pytest.raises(ApiError) as caught:
        plan_or_422(SimpleNamespace(plan=worded), PLAN_FIELDS)
    assert (caught.value.error, caught.value.field) == ("unplannable", None)


def raising(field: str, message: str) -> SimpleNamespace:
    def plan(*args: object, **kwargs: object) -> None:
        raise InputError(field, message)

    return SimpleNamespace(plan=plan)


@pytest.mark.parametrize(("runtime_field", "request_field"), [
    ("height_m", "height_m"), ("goal_xy", "goal_x"), ("image_size", "image"), ("previous_path", "previous_path"),
    ("dist", "dist"), ("cx", "cx")])
def test_input_error_field_is_data_not_text(runtime_field: str, request_field: str) -> None:
    """The request field comes from InputError.field: the message's first word says nothing (here: none)."""
    with pytest.raises(ApiError) as caught:
        plan_or_422(raising(runtime_field, "the camera is 25 m up, above a ground robot's range"), PLAN_FIELDS)
    assert (caught.value.status, caught.value.error, caught.value.field) == (422, "invalid_field", request_field)
    assert "25 m up" in caught.value.detail


def test_input_error_without_a_request_field_is_unplannable() -> None:
    """An argument the request does not carry (``noise``; a field another API maps) names no request field."""
    for fields in (PLAN_FIELDS, STEP_FIELDS):
        with pytest.raises(ApiError) as caught:
            plan_or_422(raising("noise", "noise must have shape (10, 30, 16, 2)"), fields)
        assert (caught.value.error, caught.value.field) == ("unplannable", None)
    error = input_error(InputError("goal_xy", "goal_xy must be finite"), STEP_FIELDS)
    assert (error.field, error.detail) == ("goal_data", "goal_data: goal_xy must be finite")


class FieldRaisingPlanner:
    """The real planner, but every plan raises a runtime InputError whose message does not start with its field."""

    def __init__(self, planner, field: str) -> None:
        self._planner, self.field = planner, field

    def __getattr__(self, name: str):
        return getattr(self._planner, name)

    def plan(self, *args: object, **kwargs: object) -> None:
        raise InputError(self.field, "out of the range this model was trained for")


@pytest.mark.parametrize(("runtime_field", "request_field"), [("goal_xy", "goal_x"), ("pitch_deg", "pitch_deg")])
def test_runtime_input_error_over_http(default_planner, example_png: bytes, example_form: dict[str, str],
                                       runtime_field: str, request_field: str) -> None:
    with TestClient(create_app(Settings(), planner=FieldRaisingPlanner(default_planner, runtime_field))) as c:
        r = c.post("/v1/plan", files={"image": ("a.png", example_png, "image/png")}, data=example_form)
    body = assert_error(r, 422, "invalid_field", request_field)
    assert "out of the range" in body["detail"]


def test_height_limits_are_the_runtimes(client: TestClient, example_png: bytes,
                                        example_form: dict[str, str]) -> None:
    """One source for the camera height range: the form, the NavDP reset and the settings use the runtime's."""
    schemas = client.get("/openapi.json").json()["components"]["schemas"]
    for model in ("PlanForm", "NavdpReset"):
        height = schemas[model]["properties"]["height_m"]
        bounds = height.get("anyOf", [height])[0]
        assert (bounds["minimum"], bounds["maximum"]) == (MIN_HEIGHT_M, MAX_HEIGHT_M), (model, height)
    limits = {type(m).__name__: m for m in Settings.model_fields["navdp_height_m"].metadata}
    assert (limits["Ge"].ge, limits["Le"].le) == (MIN_HEIGHT_M, MAX_HEIGHT_M)
    r = client.post("/v1/plan", files={"image": ("a.png", example_png, "image/png")},
                    data={**example_form, "height_m": str(MAX_HEIGHT_M * 1.5)})
    assert_error(r, 422, "invalid_field", "height_m")
