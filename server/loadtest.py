"""Load test of ``canonnav serve`` over loopback: HTTP overhead, throughput and latency, memory growth.

    python -m canonnav.server.loadtest                      # 30 s per client count, 1000 requests for RSS
    python -m canonnav.server.loadtest --duration 10 --json loadtest.json
    python -m canonnav.server.loadtest --image my.jpg --camera my.json --goal 6 0

It needs only the server extra (``pip install '.[server]'`` from a clone), which includes its HTTP client
(httpx). The scene is ``--image`` (PNG or JPEG) with ``--camera`` (a JSON object as in ``examples/``: fx, fy,
cx, cy, pitch_deg, height_m, optional dist and goal; default: the image's ``.json`` sibling). Without
``--image`` it is the clone's ``examples/outdoor_path.png``, found beside the package (an editable install) or
under the current directory (run from the clone); when neither has it the load test refuses (status 2) rather
than measure another image, since decode time and plan time depend on the image. The first line of its output
and the JSON report name the image used. It starts its own ``canonnav serve`` subprocess on a free loopback
port (default settings: one plan slot, a queue of 8, access log off) and measures, in this order:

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
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from canonnav.runtime import Camera, CliError, InputError, Planner
from canonnav.runtime.camera_file import MissingCameraFields, camera_from_dict, goal_from_dict, read_camera_file
from canonnav.runtime.imagefile import decode_frame

try:
    import httpx
except ImportError:  # main() answers with one line naming the extra
    httpx = None  # type: ignore[assignment]

PROG = "python -m canonnav.server.loadtest"
EXTRA_HINT = f"{PROG} needs the server extra (missing: httpx): pip install '.[server]' from a clone of canonnav-edge"
EXAMPLE = Path("examples") / "outdoor_path.png"
CAMERA_KEYS = ("fx", "fy", "cx", "cy", "pitch_deg", "height_m")
MOUNT_KEYS = ("roll_deg", "yaw_deg", "x_m", "y_m", "camera_model")
"""Optional camera JSON keys sent as form fields when present (the Camera defaults otherwise)."""
MIME = {b"\x89PNG": ("scene.png", "image/png"), b"\xff\xd8": ("scene.jpg", "image/jpeg")}


@dataclass(frozen=True)
class Scene:
    """The load test's request: image bytes and their part name and type, the camera and goal, the form."""

    path: Path
    camera_path: Path
    image: bytes
    part: tuple[str, str]  # (file name, content type)
    camera: Camera
    goal: tuple[float, float]
    form: dict[str, str]

    def describe(self) -> dict[str, Any]:
        w, h = self.camera.image_size or (None, None)
        return {"image": str(self.path), "camera": str(self.camera_path), "bytes": len(self.image),
                "size": [w, h], "goal": list(self.goal)}


def default_image() -> Path:
    """The clone's examples/outdoor_path.png: beside the package (editable install) or under the working dir."""
    for root in (Path(__file__).resolve().parents[1], Path.cwd()):
        if (root / EXAMPLE).is_file():
            return root / EXAMPLE
    raise CliError(f"no --image given and {EXAMPLE} is neither beside the package (an installed, non-editable "
                   f"package has no examples/) nor under {Path.cwd()}: run from a clone of canonnav-edge, or pass "
                   "--image FILE --camera FILE")


def load_scene(image: Path | None, camera: Path | None, goal: list[float] | None) -> Scene:
    """``--image`` / ``--camera`` / ``--goal`` (defaults: the example, the image's .json, the camera's goal)."""
    path = default_image() if image is None else image
    camera_path = path.with_suffix(".json") if camera is None else camera
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise CliError(f"--image {path}: {exc.strerror or exc}") from None
    part = MIME.get(data[:4]) or MIME.get(data[:2])
    try:
        rgb = decode_frame(data) if part else None
    except InputError:
        rgb = None
    if rgb is None:
        raise CliError(f"--image {path}: not a PNG or JPEG that OpenCV can decode")
    try:
        c = read_camera_file(camera_path)
    except InputError as exc:
        raise CliError(f"--camera {exc}") from None
    where, (w, h) = f"--camera {camera_path}", (rgb.shape[1], rgb.shape[0])
    goal = goal if goal is not None else c.get("goal")
    try:
        try:
            cam, missing = camera_from_dict(c, (w, h), source=where).with_image_size(w, h), []
        except MissingCameraFields as exc:
            missing = list(exc.fields)
        if missing or goal is None:
            raise CliError(f"{where}: missing {' '.join(missing + ([] if goal else ['goal']))}")
        gx, gy = goal_from_dict({"goal": goal}, source=where)  # type: ignore[misc]  # not None
    except InputError as exc:
        raise CliError(str(exc)) from None
    mount = {k: getattr(cam, k) for k in MOUNT_KEYS if c.get(k) is not None}
    form = {k: str(getattr(cam, k)) for k in CAMERA_KEYS} | {k: str(v) for k, v in mount.items()} | {
        "goal_x": str(gx), "goal_y": str(gy), "seed": "0"}
    if cam.dist is not None:
        form["dist"] = json.dumps(list(cam.dist))
    return Scene(path, camera_path, data, part, cam, (gx, gy), form)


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


def post(client: httpx.Client, scene: Scene, form: dict[str, str] | None = None) -> httpx.Response:
    return client.post("/v1/plan", files={"image": (scene.part[0], scene.image, scene.part[1])},
                       data=scene.form if form is None else form)


def rss_phase(url: str, pid: int, scene: Scene, requests: int) -> dict[str, Any]:
    """RSS when ready and every quarter of ``requests`` sequential plans."""
    samples = [(0, rss_mib(pid))]
    with httpx.Client(base_url=url, timeout=60) as client:
        for i in range(1, requests + 1):
            r = post(client, scene)
            assert r.status_code == 200, r.text
            if i % max(1, requests // 4) == 0:
                samples.append((i, rss_mib(pid)))
    return {"requests": requests, "rss_mib": samples, "growth_mib": samples[-1][1] - samples[0][1]}


def overhead_phase(url: str, scene: Scene, threads: int | None, blocks: int, per_block: int) -> dict[str, Any]:
    """Median HTTP round trip vs median direct Planner.plan, interleaved; plus the server's own timings."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        planner = Planner.load(threads=threads)
    rgb = decode_frame(scene.image)
    lean = {**scene.form, "include_candidates": "false"}
    rows: dict[str, list[float]] = {k: [] for k in ("http", "http_lean", "direct", "server_plan", "decode")}
    with httpx.Client(base_url=url, timeout=60) as client:
        post(client, scene)  # warm the connection
        for _ in range(blocks):
            for _ in range(per_block):
                start = time.perf_counter()
                r = post(client, scene)
                rows["http"].append((time.perf_counter() - start) * 1e3)
                out = r.json()
                rows["server_plan"].append(out["timings_ms"]["total"])
                rows["decode"].append(out["server_timings_ms"]["decode"])
                start = time.perf_counter()
                post(client, scene, lean)
                rows["http_lean"].append((time.perf_counter() - start) * 1e3)
            for _ in range(per_block):
                start = time.perf_counter()
                planner.plan(rgb, scene.camera, scene.goal, seed=0, warn=False)
                rows["direct"].append((time.perf_counter() - start) * 1e3)
    med = {k: statistics.median(v) for k, v in rows.items()}
    per_request = statistics.median(h - p for h, p in zip(rows["http"], rows["server_plan"]))
    return {"n": len(rows["direct"]), "median_ms": med, "http_minus_direct_ms": med["http"] - med["direct"],
            "lean_http_minus_direct_ms": med["http_lean"] - med["direct"],
            "median_round_trip_minus_server_plan_ms": per_request}


def client_loop(url: str, scene: Scene, stop_at: float, out: list[tuple[int, float]]) -> None:
    with httpx.Client(base_url=url, timeout=120) as client:
        while time.perf_counter() < stop_at:
            start = time.perf_counter()
            r = post(client, scene)
            out.append((r.status_code, (time.perf_counter() - start) * 1e3))
            if r.status_code == 503:
                time.sleep(float(r.headers.get("retry-after", "1")))


def throughput_phase(url: str, scene: Scene, clients: int, duration_s: float) -> dict:
    results: list[list[tuple[int, float]]] = [[] for _ in range(clients)]
    stop_at = time.perf_counter() + duration_s
    workers = [threading.Thread(target=client_loop, args=(url, scene, stop_at, results[i])) for i in range(clients)]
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


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=PROG, description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter,
                                allow_abbrev=False)
    p.add_argument("--image", type=Path, default=None, metavar="FILE",
                   help=f"PNG or JPEG to plan on (default: the clone's {EXAMPLE})")
    p.add_argument("--camera", type=Path, default=None, metavar="FILE",
                   help="its camera JSON: fx fy cx cy pitch_deg height_m [dist] [goal] (default: the image's .json)")
    p.add_argument("--goal", type=float, nargs=2, default=None, metavar=("X", "Y"),
                   help="goal in metres, robot frame (default: the camera JSON's goal)")
    p.add_argument("--duration", type=float, default=30.0, help="seconds per client count (default 30)")
    p.add_argument("--clients", type=int, nargs="+", default=[1, 4, 16], help="concurrent clients")
    p.add_argument("--requests", type=int, default=1000, help="plans between the two RSS readings")
    p.add_argument("--blocks", type=int, default=5, help="interleaved overhead blocks (default 5)")
    p.add_argument("--per-block", type=int, default=10, help="requests and direct plans per block")
    p.add_argument("--threads", type=int, default=None, help="onnxruntime threads, server and direct alike")
    p.add_argument("--json", type=Path, default=None, help="also write the results here")
    return p


def measure(args: argparse.Namespace, scene: Scene) -> dict[str, Any]:
    """Start the server, run the three phases (printing each result as it comes), stop it."""
    report: dict[str, Any] = {"cpu_count": os.cpu_count(), "threads": args.threads, "scene": scene.describe()}
    with tempfile.TemporaryDirectory() as tmp:
        log = Path(tmp) / "server.log"
        proc, url = start_server(args, log)
        try:
            report["rss"] = rss_phase(url, proc.pid, scene, args.requests)
            print(f"RSS: {report['rss']['rss_mib']} (requests, MiB)", flush=True)
            report["overhead"] = overhead_phase(url, scene, args.threads, args.blocks, args.per_block)
            print(f"overhead: {json.dumps(report['overhead'])}", flush=True)
            report["throughput"] = []
            for clients in args.clients:
                row = throughput_phase(url, scene, clients, args.duration)
                report["throughput"].append(row)
                print(f"throughput: {json.dumps(row)}", flush=True)
        finally:
            proc.send_signal(signal.SIGINT)
            proc.wait(timeout=30)
    return report


def main(argv: list[str] | None = None) -> int:
    """The exit status: 0, or 2 after one ``canonnav: error: ...`` line (no httpx, a bad scene)."""
    args = build_parser().parse_args(argv)
    try:
        if httpx is None:
            raise CliError(EXTRA_HINT)
        scene = load_scene(args.image, args.camera, args.goal)
    except CliError as exc:
        print(f"canonnav: error: {exc}", file=sys.stderr)
        return 2
    d = scene.describe()
    print(f"scene: {d['image']} ({d['size'][0]}x{d['size'][1]}, {d['bytes'] / 1e3:.0f} kB), camera {d['camera']}, "
          f"goal {d['goal']}", flush=True)
    report = measure(args, scene)
    if args.json is not None:
        args.json.write_text(json.dumps(report, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
