"""Reliability soak of ``canonnav serve`` over loopback (issue 12), the figures of the README's reliability section.

    python tests/server/soak.py --json soak.json                 # ~6 min on 2 cores
    python tests/server/soak.py --examples 40 --duration 10      # a quicker pass

Phases, each bounded in count and time, loopback only:
1. strict fuzzing: ``st run --checks all`` (schemathesis, the ``test`` extra) with ``tests/server/schemathesis.toml``
   against a server without a token and one with a token (sending it), until at least ``--min-requests`` cases;
2. load: ``python -m canonnav.server.loadtest`` with 16 clients for ``--duration`` s and the RSS growth over
   ``--plans`` plans;
3. NavDP hog: a reset with batch_size 64 (refused), then the largest batch allowed, stepped with 640x480 frames
   while a concurrent ``POST /v1/plan`` measures how long it waits;
4. slow clients: ``--half-open`` connections that never finish their headers (closed at the header deadline;
   requests beyond the connection limit get 503 meanwhile), and a body trickled at 1 byte/s (408 at the body
   deadline).
"""

from __future__ import annotations

import argparse
import io
import json
import re
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import cv2
import httpx
import numpy as np

ROOT = Path(__file__).resolve().parents[2]
CONFIG = Path(__file__).with_name("schemathesis.toml")
IMAGE, CAMERA = ROOT / "examples" / "outdoor_path.png", ROOT / "examples" / "outdoor_path.json"
INTRINSIC = [[381.36, 0.0, 319.5], [0.0, 381.36, 239.5], [0.0, 0.0, 1.0]]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Server:
    """``canonnav serve`` on a free loopback port with extra CANONNAV_* variables; a context manager."""

    def __init__(self, **env: str) -> None:
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.env = {"CANONNAV_ACCESS_LOG": "false", "CANONNAV_LOG_LEVEL": "warning", **env}
        self.log = tempfile.NamedTemporaryFile(prefix="canonnav-soak-", suffix=".log", delete=False)  # noqa: SIM115

    def __enter__(self) -> Server:
        import os

        env = {k: v for k, v in os.environ.items() if not k.startswith("CANONNAV_")} | self.env
        self.proc = subprocess.Popen([sys.executable, "-m", "canonnav.cli", "serve", "--port", str(self.port)],
                                     env=env, stdout=self.log, stderr=subprocess.STDOUT)
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                raise RuntimeError(f"server exited {self.proc.returncode}: {Path(self.log.name).read_text()[-500:]}")
            try:
                if httpx.get(f"{self.url}/healthz", timeout=1).status_code == 200 and httpx.get(
                        f"{self.url}/readyz", timeout=1, headers=self.auth).status_code == 200:
                    return self
            except httpx.HTTPError:
                pass
            time.sleep(0.2)
        raise RuntimeError("server not ready in 120 s")

    @property
    def auth(self) -> dict[str, str]:
        token = self.env.get("CANONNAV_API_TOKEN")
        return {"Authorization": f"Bearer {token}"} if token else {}

    def __exit__(self, *exc: object) -> None:
        self.proc.terminate()
        try:
            self.proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            self.proc.kill()


def fuzz(server: Server, examples: int, seed: int) -> dict[str, Any]:
    cmd = ["st", "--config-file", str(CONFIG), "run", f"{server.url}/openapi.json", "--checks", "all",
           "--max-examples", str(examples), "--seed", str(seed), "--mode", "all", "--no-color"]
    for k, v in server.auth.items():
        cmd += ["-H", f"{k}: {v}"]
    start = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=1800,
                          env={"PATH": str(Path(sys.executable).parent)} | {"HOME": tempfile.gettempdir()})
    out = proc.stdout + proc.stderr
    cases = re.search(r"(\d+) generated", out)
    failures = re.search(r"(\d+) found (\d+) unique failure", out)
    return {"token": bool(server.auth), "exit_status": proc.returncode,
            "cases": int(cases.group(1)) if cases else 0,
            "unique_failures": int(failures.group(2)) if failures else 0,
            "seconds": round(time.perf_counter() - start, 1), "tail": out.strip().splitlines()[-3:]}


def load(duration_s: float, plans: int) -> dict[str, Any]:
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "load.json"
        subprocess.run([sys.executable, "-m", "canonnav.server.loadtest", "--clients", "16", "--duration",
                        str(duration_s), "--requests", str(plans), "--json", str(out)], check=True, timeout=3600,
                       capture_output=True, cwd=ROOT)
        return json.loads(out.read_text())


def stacked_jpeg(frames: int) -> bytes:
    rgb = cv2.imread(str(IMAGE))
    return cv2.imencode(".jpg", np.concatenate([rgb] * frames, axis=0))[1].tobytes()


def navdp_hog(server: Server) -> dict[str, Any]:
    """The hog of issue 12 item 1, now bounded: batch 64 refused; the largest allowed batch vs a concurrent plan."""
    camera = json.loads(CAMERA.read_text())
    with httpx.Client(base_url=server.url, timeout=120, headers=server.auth) as c:
        refused = c.post("/navigator_reset", json={"intrinsic": INTRINSIC, "batch_size": 64})
        limit = c.get("/openapi.json").json()["components"]["schemas"]["NavdpReset"]["properties"]["batch_size"]
        batch = int(limit["maximum"])
        assert c.post("/navigator_reset", json={"intrinsic": INTRINSIC, "batch_size": batch}).status_code == 200
        goals = json.dumps({"goal_x": [6.0] * batch, "goal_y": [0.0] * batch})
        body = stacked_jpeg(batch)
        timings: dict[str, Any] = {}

        def step() -> None:
            t0 = time.perf_counter()
            r = c.post("/pointgoal_step", files={"image": ("s.jpg", io.BytesIO(body).getvalue(), "image/jpeg")},
                       data={"goal_data": goals})
            timings["step"] = (r.status_code, round(time.perf_counter() - t0, 3))

        thread = threading.Thread(target=step)
        thread.start()
        time.sleep(0.05)
        form = {k: str(camera[k]) for k in ("fx", "fy", "cx", "cy", "pitch_deg", "height_m")}
        form.update(goal_x="8", goal_y="0.5", seed="0", include_candidates="false")
        t0 = time.perf_counter()
        r = c.post("/v1/plan", data=form, files={"image": ("a.png", IMAGE.read_bytes(), "image/png")})
        plan_s = time.perf_counter() - t0
        thread.join()
    return {"batch_64": [refused.status_code, refused.json().get("detail")], "max_batch": batch,
            "step_status_s": timings["step"], "concurrent_plan_status": r.status_code,
            "concurrent_plan_s": round(plan_s, 3),
            "concurrent_plan_queue_wait_s": round(r.json()["server_timings_ms"]["queue_wait"] / 1e3, 3)
            if r.status_code == 200 else None}


def slow_clients(server: Server, half_open: int) -> dict[str, Any]:
    socks = []
    for _ in range(half_open):
        s = socket.create_connection(("127.0.0.1", server.port), timeout=30)
        s.sendall(b"POST /v1/plan HTTP/1.1\r\nHost: 127.0.0.1\r\n")  # never ends its headers
        socks.append(s)
    time.sleep(0.5)
    try:
        during = httpx.get(f"{server.url}/healthz", timeout=5).status_code
    except httpx.HTTPError as exc:
        during = type(exc).__name__
    start = time.perf_counter()
    closed = 0
    for s in socks:
        s.settimeout(max(0.1, 30 - (time.perf_counter() - start)))
        try:
            closed += s.recv(16) == b""
        except OSError:
            pass
        s.close()
    all_closed_s = time.perf_counter() - start
    after = httpx.get(f"{server.url}/healthz", timeout=5).status_code
    trickle = socket.create_connection(("127.0.0.1", server.port), timeout=60)
    trickle.sendall(b"POST /navigator_reset HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: application/json\r\n"
                    b"Content-Length: 1000\r\n\r\n")
    t0, reply = time.perf_counter(), b""
    trickle.settimeout(1.0)
    while not reply and time.perf_counter() - t0 < 120:
        try:
            trickle.sendall(b" ")
            reply = trickle.recv(4096)
        except TimeoutError:
            continue
        except OSError:
            break
    trickle.close()
    return {"half_open": half_open, "healthz_while_held": during, "closed_by_server": closed,
            "all_closed_after_s": round(all_closed_s, 1), "healthz_after": after,
            "trickle_reply": reply.split(b"\r\n", 1)[0].decode(errors="replace"),
            "trickle_cut_after_s": round(time.perf_counter() - t0, 1)}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python tests/server/soak.py", description=__doc__.split("\n")[0])
    p.add_argument("--examples", type=int, default=150, help="schemathesis examples per operation (default 150)")
    p.add_argument("--min-requests", type=int, default=1000, help="fuzz cases to reach per server (default 1000)")
    p.add_argument("--duration", type=float, default=60.0, help="seconds of the 16-client load (default 60)")
    p.add_argument("--plans", type=int, default=2000, help="plans between the RSS readings (default 2000)")
    p.add_argument("--half-open", type=int, default=200, help="half-open connections (default 200)")
    p.add_argument("--json", type=Path, default=None)
    args = p.parse_args(argv)
    report: dict[str, Any] = {"fuzz": []}
    for env in ({}, {"CANONNAV_API_TOKEN": "soak-token"}):
        with Server(**env) as server:
            seed, cases, runs = 1, 0, []
            while cases < args.min_requests and seed <= 10:
                runs.append(fuzz(server, args.examples, seed))
                cases += runs[-1]["cases"]
                seed += 1
            report["fuzz"].append({"token": bool(env), "cases": cases,
                                   "unique_failures": sum(r["unique_failures"] for r in runs),
                                   "exit_statuses": [r["exit_status"] for r in runs], "runs": runs})
            print(f"fuzz (token: {bool(env)}): {cases} cases, "
                  f"{report['fuzz'][-1]['unique_failures']} unique failures", flush=True)
    with Server() as server:
        report["navdp_hog"] = navdp_hog(server)
        print("navdp hog:", json.dumps(report["navdp_hog"]), flush=True)
        report["slow_clients"] = slow_clients(server, args.half_open)
        print("slow clients:", json.dumps(report["slow_clients"]), flush=True)
    report["load"] = load(args.duration, args.plans)
    print("load:", json.dumps({k: v for k, v in report["load"].items() if k != "scene"})[:1500], flush=True)
    if args.json is not None:
        args.json.write_text(json.dumps(report, indent=1) + "\n")
    ok = all(f["unique_failures"] == 0 and f["cases"] >= args.min_requests for f in report["fuzz"])
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
