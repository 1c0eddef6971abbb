"""Load shedding: K plans at once, a bounded queue, 503 + Retry-After beyond it; plans run off the event loop."""

from __future__ import annotations

import asyncio
import threading
import time

import httpx
import pytest

from canonnav.server.app import create_app
from canonnav.server.concurrency import PlanLimiter
from canonnav.server.errors import ApiError
from canonnav.server.settings import Settings


class SlowPlanner:
    """Wraps the real planner: each plan also sleeps, and the peak number of simultaneous plans is recorded."""

    def __init__(self, planner, delay_s: float) -> None:
        self._planner, self.delay_s = planner, delay_s
        self._lock = threading.Lock()
        self.active = self.peak = 0

    def __getattr__(self, name: str):
        return getattr(self._planner, name)

    def plan(self, *args, **kwargs):
        with self._lock:
            self.active += 1
            self.peak = max(self.peak, self.active)
        try:
            time.sleep(self.delay_s)
            return self._planner.plan(*args, **kwargs)
        finally:
            with self._lock:
                self.active -= 1


def test_limiter_admission() -> None:
    async def main() -> None:
        limiter = PlanLimiter(max_running=1, max_queued=1, retry_after_s=3)
        gate = threading.Event()
        first = asyncio.ensure_future(limiter.run(gate.wait, 5))
        second = asyncio.ensure_future(limiter.run(lambda: "second"))
        await asyncio.sleep(0.05)
        assert (limiter.running, limiter.queued) == (1, 1)
        with pytest.raises(ApiError) as refused:
            await limiter.run(lambda: "third")
        assert refused.value.status == 503 and refused.value.headers == {"Retry-After": "3"}
        gate.set()
        assert (await first)[0] is True
        result, waited = await second
        assert result == "second" and waited > 0.0
        assert (limiter.running, limiter.queued, limiter.rejected) == (0, 0, 1)

    asyncio.run(main())


def test_overload_gives_only_200_and_503(default_planner, example_png: bytes, example_form: dict[str, str]) -> None:
    """12 simultaneous plans against K=2 running + 2 queued: every answer is 200 or 503 with Retry-After,
    never more than K plans execute at once, and /healthz answers while the plans run."""
    slow = SlowPlanner(default_planner, delay_s=0.3)
    app = create_app(Settings(max_concurrency=2, max_queue=2, retry_after_s=2), planner=slow)

    async def main() -> tuple[list[httpx.Response], float]:
        async with app.router.lifespan_context(app):
            transport = httpx.ASGITransport(app=app)
            async with httpx.AsyncClient(transport=transport, base_url="http://localhost", timeout=60) as client:
                files = {"image": ("a.png", example_png, "image/png")}
                start = time.perf_counter()
                plans = [asyncio.ensure_future(client.post("/v1/plan", files=files, data=example_form))
                         for _ in range(12)]
                await asyncio.sleep(0.05)
                health = await client.get("/healthz")  # while the first plans sleep in their threads
                health_s = time.perf_counter() - start
                assert health.status_code == 200
                return list(await asyncio.gather(*plans)), health_s

    responses, health_s = asyncio.run(main())
    statuses = sorted(r.status_code for r in responses)
    assert set(statuses) == {200, 503}, statuses
    assert statuses.count(200) >= 4  # K running + the queue
    for r in responses:
        if r.status_code == 503:
            assert r.headers["retry-after"] == "2"
            assert r.json()["error"] == "overloaded"
    assert slow.peak == 2  # K plans overlapped in worker threads, never more
    assert health_s < 0.25, f"/healthz took {health_s:.3f} s while plans ran: the event loop was blocked"
