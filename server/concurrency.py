"""Bounded concurrency for plans: K run at once in worker threads, a short queue waits, the rest get 503.

Plans are CPU-bound (onnxruntime releases the GIL), so they run off the event loop in a dedicated
thread pool of K threads; health, metrics and NavDP resets keep answering while plans run. A request
that finds K running and the queue full is refused at once with ``503`` and ``Retry-After`` instead of
waiting an unbounded time.
"""

from __future__ import annotations

import time
from collections.abc import Awaitable, Callable
from typing import TypeVar

import anyio
import anyio.to_thread

from .errors import ApiError

__all__ = ["ABANDON_CHECK_AFTER_S", "Abandoned", "PlanLimiter"]

T = TypeVar("T")

ABANDON_CHECK_AFTER_S = 0.05
"""A request that waited at least this long for its slot is checked for a gone client before it runs (one that
got its slot at once is not: its client was there a moment ago, and the check costs ~10 ms)."""


class Abandoned(ApiError):
    """The client went away while its request waited for a plan slot: dropped, never planned. Rendered as
    499 (nginx's "client closed request"), which no client reads; the access log and metrics see it."""

    def __init__(self, waited_s: float) -> None:
        super().__init__(499, "client_closed_request",
                         f"the client went away after {waited_s:.3f} s in the queue; dropped before planning")
        self.waited_s = waited_s


class PlanLimiter:
    """Admission control for plans; all bookkeeping happens on the event loop (no locks needed).

    Admission counts plans: a request that makes k plans (a NavDP batch of k frames) takes k of the
    K + queue places, and runs in one slot once it is admitted."""

    def __init__(self, max_running: int, max_queued: int, retry_after_s: int) -> None:
        if max_running < 1 or max_queued < 0:
            raise ValueError(f"need max_running >= 1 and max_queued >= 0, got {max_running}, {max_queued}")
        self.max_running, self.max_queued, self.retry_after_s = max_running, max_queued, retry_after_s
        self._slots = anyio.Semaphore(max_running)  # the K plan slots, FIFO
        self._threads = anyio.CapacityLimiter(max_running)  # our own worker threads, not starlette's pool
        self._admitted = 0  # plans of the running and queued requests
        self._waiting = 0  # requests admitted and waiting for a slot
        self._running = 0
        self.rejected = 0
        self.abandoned = 0

    @property
    def running(self) -> int:
        """Requests executing in a worker thread now."""
        return self._running

    @property
    def queued(self) -> int:
        """Admitted requests waiting for a worker thread."""
        return self._waiting

    @property
    def capacity(self) -> int:
        """Plans admitted at once: K running + the queue."""
        return self.max_running + self.max_queued

    def _admit(self, cost: int) -> None:
        if self._admitted + cost > self.capacity:
            self.rejected += 1
            what = "a plan" if cost == 1 else f"a batch of {cost} plans"
            raise ApiError(503, "overloaded",
                           f"{self._running} requests running and {self._waiting} queued, {self._admitted} plans "
                           f"admitted (limit {self.max_running} + {self.max_queued}); no room for {what}; retry in "
                           f"{self.retry_after_s} s", headers={"Retry-After": str(self.retry_after_s)})
        self._admitted += cost

    async def run(self, fn: Callable[..., T], *args: object, cost: int = 1,
                  abandoned: Callable[[], Awaitable[bool]] | None = None) -> tuple[T, float]:
        """Run ``fn(*args)`` in a worker thread once a slot is free; returns (result, seconds queued).

        ``cost``: the plans the call makes (a NavDP batch of k frames: k), counted against K + queue in
        admission; ApiError 503 (with Retry-After) when they do not fit. ``abandoned``: awaited once the slot
        is free; True (the client has gone) drops the call before it runs (raises ``Abandoned``). If the
        caller is cancelled, the thread still finishes before its slot is released, so at most K calls ever
        execute at once.
        """
        if not 1 <= cost <= self.capacity:
            raise ValueError(f"cost must be in [1, {self.capacity}], got {cost!r}")
        self._admit(cost)
        self._waiting += 1
        waiting = True
        queued_at = time.perf_counter()
        try:
            async with self._slots:
                self._waiting -= 1
                waiting = False
                waited = time.perf_counter() - queued_at
                if abandoned is not None and waited >= ABANDON_CHECK_AFTER_S and await abandoned():
                    self.abandoned += 1
                    raise Abandoned(waited)
                self._running += 1
                try:
                    result = await anyio.to_thread.run_sync(lambda: fn(*args), limiter=self._threads)
                finally:
                    self._running -= 1
        finally:
            if waiting:  # cancelled while queued
                self._waiting -= 1
            self._admitted -= cost
        return result, waited
