"""``canonnav serve`` as a real process: plans over loopback HTTP; a bad model directory exits non-zero with
one clear line; the CLI and the server never import torch, and the CLI imports FastAPI only for ``serve``."""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import httpx
import numpy as np
import pytest

from canonnav.models import default_model_dir
from canonnav.server.cli import SERVER_HINT

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[2]
SERVE = [sys.executable, "-m", "canonnav.cli", "serve"]  # the canonnav front door, as the console script runs it
BLOCK = textwrap.dedent("""
    import importlib.abc, sys

    class Block(importlib.abc.MetaPathFinder):
        def find_spec(self, name, path=None, target=None):
            if name.split(".")[0] in BLOCKED:
                raise ImportError(f"{name} is blocked in this test")
            return None

    sys.meta_path.insert(0, Block())
""")


DEFAULT = json.loads((default_model_dir() / "manifest.json").read_text())

def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def clean_env(**extra: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("CANONNAV_")}
    return {**env, **extra}


def wait_ready(proc: subprocess.Popen, url: str, timeout_s: float = 90.0) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise AssertionError(f"server exited with {proc.returncode}: {proc.stderr.read()}")
        try:
            if httpx.get(f"{url}/readyz", timeout=1.0).status_code == 200:
                return
        except httpx.TransportError:
            pass
        time.sleep(0.2)
    raise AssertionError("server not ready in time")


def test_serve_plans_over_http(example_png: bytes, example_form: dict[str, str], metric_model_dir: Path) -> None:
    """On a model with metric waypoints (conftest ``metric_model_dir``): a lowest camera height to warn below."""
    metric = json.loads((metric_model_dir / "manifest.json").read_text())
    low_camera_m = metric["trajectory_normalization"]["min_camera_height_m"] / 2
    port = free_port()
    url = f"http://127.0.0.1:{port}"
    proc = subprocess.Popen([*SERVE, "--model", str(metric_model_dir), "--port", str(port), "--threads", "2",
                             "--max-concurrency", "1"],
                            env=clean_env(CANONNAV_MAX_QUEUE="3", CANONNAV_ACCESS_LOG="false"),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        wait_ready(proc, url)
        with httpx.Client(base_url=url, timeout=30) as client:
            assert client.get("/healthz").json() == {"status": "ok"}
            assert client.get("/v1/model").json()["name"] == metric["name"]
            r = client.post("/v1/plan", files={"image": ("scene.png", example_png, "image/png")}, data=example_form)
            assert r.status_code == 200, r.text
            out = r.json()
            assert np.asarray(out["candidates"]).shape[1:] == (16, 2) and out["model"]["trained"] is metric["trained"]
            bad = client.post("/v1/plan", files={"image": ("scene.png", example_png, "image/png")},
                              data={**example_form, "pitch_deg": "85"})
            assert bad.status_code == 422 and bad.json()["field"] == "pitch_deg"
            metrics = client.get("/metrics").text
            assert 'canonnav_http_requests_total{method="POST",route="/v1/plan",status="200"} 1.0' in metrics
            low = {**example_form, "height_m": str(low_camera_m)}  # below the model's min_camera_height_m
            for _ in range(2):
                r = client.post("/v1/plan", files={"image": ("scene.png", example_png, "image/png")}, data=low)
                assert r.status_code == 200 and "min_camera_height_m" in r.json()["warning"], r.text
    finally:
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=30)
    assert proc.returncode == 0 and "Traceback" not in err, err  # Ctrl-C: graceful shutdown, nothing more
    assert ("untrained" in err) is not metric["trained"]  # an untrained model's warning, once at startup
    assert "1 plan slot(s), queue 3" in err  # flags and CANONNAV_* variables both reached the settings
    # the low camera: one log line per request, at WARNING, and no raw `warnings` line (path:line: Category: ...)
    low_lines = [line for line in err.splitlines() if "min_camera_height_m" in line]
    assert len(low_lines) == 2 and all("warning" in line.lower() and "POST /v1/plan: " in line
                                       for line in low_lines), err
    assert "CameraRangeWarning" not in err and "warnings.warn" not in err and not re.search(r"\.py:\d+: ", err), err


def test_sigterm_shuts_down_gracefully() -> None:
    """systemd / docker stop send SIGTERM: the same graceful shutdown as Ctrl-C and exit status 0
    (uvicorn alone re-raises the signal afterwards: status 143)."""
    port = free_port()
    proc = subprocess.Popen([*SERVE, "--port", str(port)], env=clean_env(CANONNAV_ACCESS_LOG="false"),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        wait_ready(proc, f"http://127.0.0.1:{port}")
    finally:
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=30)
    assert proc.returncode == 0, err
    assert "Application shutdown complete" in err and "Traceback" not in err, err


def corrupted_model(tmp: Path) -> Path:
    model = tmp / "corrupted"
    shutil.copytree(default_model_dir(), model)
    data = bytearray((model / "denoiser.onnx").read_bytes())
    data[len(data) // 2] ^= 0xFF
    (model / "denoiser.onnx").write_bytes(bytes(data))
    return model


def bad_manifest(tmp: Path) -> Path:
    model = tmp / "bad_manifest"
    shutil.copytree(default_model_dir(), model)
    (model / "manifest.json").write_text("{not json")
    return model


@pytest.mark.parametrize(("make", "message"), [
    (lambda tmp: tmp / "missing", "no manifest.json"),
    (corrupted_model, "sha256"),
    (bad_manifest, "not valid JSON"),
], ids=["missing", "corrupted", "bad-manifest"])
def test_serve_refuses_a_bad_model(tmp_path: Path, make, message: str) -> None:
    model = make(tmp_path)
    proc = subprocess.run([*SERVE, "--model", str(model), "--port", str(free_port())], env=clean_env(),
                          capture_output=True, text=True, timeout=90)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()  # the model is checked before uvicorn starts: no uvicorn lines
    assert len(lines) == 1 and lines[0].startswith("canonnav: error: ") and message in lines[0], proc.stderr


def test_serve_refuses_a_port_in_use() -> None:
    """The address is bound before the model loads: a port in use is status 2 and one line, at once."""
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        start = time.monotonic()
        proc = subprocess.run([*SERVE, "--port", str(port)], env=clean_env(), capture_output=True, text=True,
                              timeout=90)
        elapsed = time.monotonic() - start
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.strip().splitlines() == [
        f"canonnav: error: cannot serve on 127.0.0.1:{port}: Address already in use"], proc.stderr
    assert elapsed < 30, elapsed  # no model load and warm-up before the refusal (generous: a loaded CI box)


def run_blocked(blocked: set[str], body: str) -> subprocess.CompletedProcess:
    script = f"BLOCKED = {sorted(blocked)!r}\n" + BLOCK + textwrap.dedent(body)
    return subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120,
                          env=clean_env(), cwd=ROOT)


def not_installed(modules: set[str], body: str) -> subprocess.CompletedProcess:
    """Run ``body`` with ``modules`` absent as if not installed (find_spec gives None, import fails)."""
    script = f"import sys\nsys.modules.update(dict.fromkeys({sorted(modules)!r}))\n" + textwrap.dedent(body)
    return subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120,
                          env=clean_env(), cwd=ROOT)


def test_serve_without_the_server_extra() -> None:
    proc = not_installed({"fastapi", "fastapi_offline", "uvicorn"}, """
        from canonnav.cli import main
        raise SystemExit(main(["serve"]))
    """)
    assert proc.returncode == 2, proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1 and "Traceback" not in proc.stderr, proc.stderr
    assert "needs the server extra" in proc.stderr and "pip install '.[server]'" in proc.stderr, proc.stderr
    # the serve subcommand itself, whoever calls it: a CliError naming the extra
    proc = not_installed({"fastapi_offline"}, """
        import argparse
        from canonnav.runtime import CliError
        from canonnav.server import cli
        try:
            cli.run(cli.build_parser(argparse.ArgumentParser()).parse_args([]))
        except CliError as exc:
            print(exc)
    """)
    assert proc.stdout.startswith(f"{SERVER_HINT} (missing: fastapi_offline"), proc.stdout + proc.stderr


def test_loadtest_without_httpx_names_the_extra() -> None:
    proc = not_installed({"httpx"}, """
        import runpy
        runpy.run_module("canonnav.server.loadtest", run_name="__main__")
    """)
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.strip().splitlines() == [
        "canonnav: error: python -m canonnav.server.loadtest needs the server extra (missing: httpx): "
        "pip install '.[server]' from a clone of canonnav-edge"], proc.stderr


def test_server_never_imports_torch(example_png: bytes, example_form: dict[str, str]) -> None:
    proc = run_blocked({"torch"}, f"""
        import sys, warnings
        import canonnav.cli, canonnav.runtime.cli, canonnav.server.cli
        assert "fastapi" not in sys.modules, "the CLI imports FastAPI at import time"
        warnings.simplefilter("ignore")
        from fastapi.testclient import TestClient
        from canonnav.server.app import create_app
        with TestClient(create_app(), base_url="http://localhost") as client:
            r = client.post("/v1/plan", files={{"image": ("a.png", open({str(ROOT / 'examples/outdoor_path.png')!r},
                            "rb").read(), "image/png")}}, data={json.dumps(example_form)})
            assert r.status_code == 200, r.text
        heavy = [m for m in ("torch", "transformers", "onnx") if m in sys.modules]
        assert not heavy, heavy
        print("OK")
    """)
    assert proc.returncode == 0 and proc.stdout.strip() == "OK", proc.stderr


def test_serve_help_and_unavailable_provider(capsys: pytest.CaptureFixture[str]) -> None:
    from canonnav.cli import main

    assert main(["serve", "--help"]) == 0
    out = capsys.readouterr().out
    assert all(flag in out for flag in ("--model", "--host", "--port", "--threads", "--max-concurrency",
                                        "--max-queue", "--verbose", "docs/server.md"))
    proc = subprocess.run([*SERVE, "--port", str(free_port())], capture_output=True, text=True, timeout=90,
                          env=clean_env(CANONNAV_PROVIDERS='["NoSuchExecutionProvider"]',
                                        CANONNAV_STRICT_PROVIDERS="1"))
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("canonnav: error: providers"), proc.stderr
    assert "CPUExecutionProvider" in lines[0], proc.stderr  # names the available ones
