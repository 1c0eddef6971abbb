"""Load test of ``canonnav serve`` over loopback: HTTP overhead, throughput and latency, memory growth.

    python -m canonnav.server.loadtest                      # 30 s per client count, 1000 requests for RSS
    python -m canonnav.server.loadtest --duration 10 --json loadtest.json

It needs only the server extra (``pip install '.[server]'`` from a clone), which includes its HTTP client
(httpx). It starts its own ``canonnav serve`` subprocess on a free loopback port (default settings: one plan
slot, a queue of 8, access log off) and measures, in this order:

1. RSS of the server (``/proc/<pid>/status`` VmRSS) when ready and after ``--requests`` plans;
2. HTTP overhead: round trips of ``POST /v1/plan`` against direct ``Planner.plan`` calls on the same
   model and the same (already decoded) image, interleaved in blocks so drift hits both alike;
3. throughput and p50/p99 latency with 1, 4 and 16 concurrent clients for ``--duration`` seconds each.
   Clients honour ``503`` + ``Retry-After`` by sleeping, as a well-behaved robot would.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
import warnings
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from canonnav.runtime import Camera, Planner

try:
    import httpx
except ImportError:
    sys.exit("python -m canonnav.server.loadtest needs the server extra (httpx): pip install '.[server]' from a "
             "clone of canonnav-edge")

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def scene() -> tuple[bytes, dict[str, str]]:
    """The example PNG and its camera + goal as form fields (a synthetic image if examples/ is absent)."""
    png, cam = EXAMPLES / "outdoor_path.png", EXAMPLES / "outdoor_path.json"
    if png.is_file() and cam.is_file():
        c = json.loads(cam.read_text())
        form = {k: str(c[k]) for k in ("fx", "fy", "cx", "cy", "pitch_deg", "height_m")}
        return png.read_bytes(), {**form, "goal_x": str(c["goal"][0]), "goal_y": str(c["goal"][1]), "seed": "0"}
    image = np.random.default_rng(0).integers(0, 256, (480, 640, 3), dtype=np.uint8)
    form = {"fx": "381.36", "fy": "381.36", "cx": "319.5", "cy": "239.5", "pitch_deg": "12", "height_m": "0.6"}
    return cv2.imencode(".png", image)[1].tobytes(), {**form, "goal_x": "8", "goal_y": "0.5", "seed": "0"}


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def rss_mib(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    raise RuntimeError("no VmRSS")


def start_server(args: argparse.Namespace, log: Path) -> tuple[subprocess.Popen, str]:
    port = free_port()
    cmd = [sys.executable, "-m", "canonnav.cli", "serve", "--port", str(port)]
    if args.threads is not None:
        cmd += ["--threads", str(args.threads)]
    env = {**os.environ, "CANONNAV_ACCESS_LOG": "false"}
    proc = subprocess.Popen(cmd, env=env, stdout=log.open("w"), stderr=subprocess.STDOUT)
    url = f"http://127.0.0.1:{port}"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise SystemExit(f"server exited with {proc.returncode}:\n{log.read_text()}")
        try:
            if httpx.get(f"{url}/readyz", timeout=1).status_code == 200:
                return proc, url
        except httpx.TransportError:
            time.sleep(0.2)
    proc.kill()
    raise SystemExit("server not ready after 120 s")


def post(client: httpx.Client, image: bytes, form: dict[str, str]) -> httpx.Response:
    return client.post("/v1/plan", files={"image": ("scene.png", image, "image/png")}, data=form)


def rss_phase(url: str, pid: int, image: bytes, form: dict[str, str], requests: int) -> dict[str, Any]:
    """RSS when ready and every quarter of ``requests`` sequential plans."""
    samples = [(0, rss_mib(pid))]
    with httpx.Client(base_url=url, timeout=60) as client:
        for i in range(1, requests + 1):
            assert post(client, image, form).status_code == 200
            if i % max(1, requests // 4) == 0:
                samples.append((i, rss_mib(pid)))
    return {"requests": requests, "rss_mib": samples, "growth_mib": samples[-1][1] - samples[0][1]}


def overhead_phase(url: str, image: bytes, form: dict[str, str], threads: int | None, blocks: int,
                   per_block: int) -> dict[str, Any]:
    """Median HTTP round trip vs median direct Planner.plan, interleaved; plus the server's own timings."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        planner = Planner.load(threads=threads)
    rgb = cv2.cvtColor(cv2.imdecode(np.frombuffer(image, np.uint8), cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
    f = {k: float(v) for k, v in form.items()}
    camera = Camera(f["fx"], f["fy"], f["cx"], f["cy"], f["pitch_deg"], f["height_m"])
    lean = {**form, "include_candidates": "false"}
    rows: dict[str, list[float]] = {k: [] for k in ("http", "http_lean", "direct", "server_plan", "decode")}
    with httpx.Client(base_url=url, timeout=60) as client:
        post(client, image, form)  # warm the connection
        for _ in range(blocks):
            for _ in range(per_block):
                start = time.perf_counter()
                r = post(client, image, form)
                rows["http"].append((time.perf_counter() - start) * 1e3)
                out = r.json()
                rows["server_plan"].append(out["timings_ms"]["total"])
                rows["decode"].append(out["server_timings_ms"]["decode"])
                start = time.perf_counter()
                post(client, image, lean)
                rows["http_lean"].append((time.perf_counter() - start) * 1e3)
            for _ in range(per_block):
                start = time.perf_counter()
                planner.plan(rgb, camera, (f["goal_x"], f["goal_y"]), seed=0)
                rows["direct"].append((time.perf_counter() - start) * 1e3)
    med = {k: statistics.median(v) for k, v in rows.items()}
    per_request = statistics.median(h - p for h, p in zip(rows["http"], rows["server_plan"]))
    return {"n": len(rows["direct"]), "median_ms": med, "http_minus_direct_ms": med["http"] - med["direct"],
            "lean_http_minus_direct_ms": med["http_lean"] - med["direct"],
            "median_round_trip_minus_server_plan_ms": per_request}


def client_loop(url: str, image: bytes, form: dict[str, str], stop_at: float, out: list[tuple[int, float]]) -> None:
    with httpx.Client(base_url=url, timeout=120) as client:
        while time.perf_counter() < stop_at:
            start = time.perf_counter()
            r = post(client, image, form)
            out.append((r.status_code, (time.perf_counter() - start) * 1e3))
            if r.status_code == 503:
                time.sleep(float(r.headers.get("retry-after", "1")))


def throughput_phase(url: str, image: bytes, form: dict[str, str], clients: int, duration_s: float) -> dict:
    results: list[list[tuple[int, float]]] = [[] for _ in range(clients)]
    stop_at = time.perf_counter() + duration_s
    workers = [threading.Thread(target=client_loop, args=(url, image, form, stop_at, results[i]))
               for i in range(clients)]
    start = time.perf_counter()
    for w in workers:
        w.start()
    for w in workers:
        w.join()
    elapsed = time.perf_counter() - start
    flat = [r for rs in results for r in rs]
    ok = np.array([ms for status, ms in flat if status == 200])
    statuses = {str(s): sum(1 for st, _ in flat if st == s) for s in sorted({st for st, _ in flat})}
    return {"clients": clients, "seconds": round(elapsed, 2), "statuses": statuses,
            "plans_per_s": round(len(ok) / elapsed, 2),
            "p50_ms": round(float(np.percentile(ok, 50)), 1) if len(ok) else None,
            "p99_ms": round(float(np.percentile(ok, 99)), 1) if len(ok) else None}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m canonnav.server.loadtest", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--duration", type=float, default=30.0, help="seconds per client count (default 30)")
    p.add_argument("--clients", type=int, nargs="+", default=[1, 4, 16], help="concurrent clients")
    p.add_argument("--requests", type=int, default=1000, help="plans between the two RSS readings")
    p.add_argument("--blocks", type=int, default=5, help="interleaved overhead blocks (default 5)")
    p.add_argument("--per-block", type=int, default=10, help="requests and direct plans per block")
    p.add_argument("--threads", type=int, default=None, help="onnxruntime threads, server and direct alike")
    p.add_argument("--json", type=Path, default=None, help="also write the results here")
    args = p.parse_args(argv)
    image, form = scene()
    report: dict[str, Any] = {"cpu_count": os.cpu_count(), "threads": args.threads}
    with tempfile.TemporaryDirectory() as tmp:
        log = Path(tmp) / "server.log"
        proc, url = start_server(args, log)
        try:
            report["rss"] = rss_phase(url, proc.pid, image, form, args.requests)
            print(f"RSS: {report['rss']['rss_mib']} (requests, MiB)", flush=True)
            report["overhead"] = overhead_phase(url, image, form, args.threads, args.blocks, args.per_block)
            print(f"overhead: {json.dumps(report['overhead'])}", flush=True)
            report["throughput"] = []
            for clients in args.clients:
                row = throughput_phase(url, image, form, clients, args.duration)
                report["throughput"].append(row)
                print(f"throughput: {json.dumps(row)}", flush=True)
        finally:
            proc.send_signal(signal.SIGINT)
            proc.wait(timeout=30)
    if args.json is not None:
        args.json.write_text(json.dumps(report, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
