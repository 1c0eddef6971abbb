"""Fixtures of the server tests: one app on the session's default planner, the example scene as a form."""

from __future__ import annotations

import json
import os
from collections.abc import Iterator
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from canonnav.server.app import create_app
from canonnav.server.settings import Settings

ROOT = Path(__file__).resolve().parents[2]
EXAMPLE_IMAGE = ROOT / "examples" / "outdoor_path.png"
EXAMPLE_CAMERA = json.loads((ROOT / "examples" / "outdoor_path.json").read_text())


TEST_HOSTS = '["127.0.0.1", "localhost", "::1", "testserver"]'
"""The trusted hosts of the tests' apps: loopback (the default) plus the Host that Starlette's TestClient sends.
Set at import as well, for the apps test modules build at import time (schemathesis)."""
os.environ["CANONNAV_TRUSTED_HOSTS"] = TEST_HOSTS


@pytest.fixture(scope="session", autouse=True)
def _no_canonnav_env() -> Iterator[None]:
    """A developer's CANONNAV_* variables (a token, a model) must not leak into the tests."""
    with pytest.MonkeyPatch.context() as mp:
        for key in list(os.environ):
            if key.startswith("CANONNAV_"):
                mp.delenv(key)
        mp.setenv("CANONNAV_TRUSTED_HOSTS", TEST_HOSTS)
        yield


@pytest.fixture(scope="module")
def client(default_planner) -> Iterator[TestClient]:
    """The app with default settings on the shared planner, lifespan entered."""
    with TestClient(create_app(Settings(), planner=default_planner)) as c:
        yield c


@pytest.fixture(scope="session")
def example_png() -> bytes:
    return EXAMPLE_IMAGE.read_bytes()


@pytest.fixture
def example_form() -> dict[str, str]:
    """The example's camera and goal as multipart form fields (strings, as a client sends them)."""
    c = EXAMPLE_CAMERA
    form = {k: str(c[k]) for k in ("fx", "fy", "cx", "cy", "pitch_deg", "height_m")}
    form.update(goal_x=str(c["goal"][0]), goal_y=str(c["goal"][1]), seed="0")
    return form
