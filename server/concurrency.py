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

    The rule, fair by request and by plan: admission counts requests, each (a single plan, or a NavDP batch of
    k frames) takes one of the K + queue places; the slot is taken per plan, FIFO, so a batch plans its frames
    one at a time and gives the slot back between them (``run_steps``): a request queued behind a batch waits for
    one of its plans, not for all k. A batch's size is bounded where it is set (CANONNAV_NAVDP_MAX_BATCH)."""

    def __init__(self, max_running: int, max_queued: int, retry_after_s: int) -> None:
        if max_running < 1 or max_queued < 0:
            raise ValueError(f"need max_running >= 1 and max_queued >= 0, got {max_running}, {max_queued}")
        self.max_running, self.max_queued, self.retry_after_s = max_running, max_queued, retry_after_s
        self._slots = anyio.Semaphore(max_running)  # the K plan slots, FIFO
        self._threads = anyio.CapacityLimiter(max_running)  # our own worker threads, not starlette's pool
        self._admitted = 0  # the running and queued requests
        self._waiting = 0  # plans of admitted requests waiting for a slot
        self._running = 0
        self.rejected = 0
        self.abandoned = 0

    @property
    def running(self) -> int:
        """Plans executing in a worker thread now."""
        return self._running

    @property
    def queued(self) -> int:
        """Plans of admitted requests waiting for a slot."""
        return self._waiting

    @property
    def capacity(self) -> int:
        """Requests admitted at once: K running + the queue."""
        return self.max_running + self.max_queued

    def _admit(self, cost: int) -> None:
        if self._admitted + cost > self.capacity:
            self.rejected += 1
            raise ApiError(503, "overloaded",
                           f"{self._running} plans running and {self._waiting} waiting, {self._admitted} requests "
                           f"admitted (limit {self.max_running} + {self.max_queued}); no room for this request; "
                           f"retry in {self.retry_after_s} s", headers={"Retry-After": str(self.retry_after_s)})
        self._admitted += cost

    async def run(self, fn: Callable[..., T], *args: object,
                  abandoned: Callable[[], Awaitable[bool]] | None = None) -> tuple[T, float]:
        """Run ``fn(*args)`` in a worker thread once a slot is free; returns (result, seconds queued).

        ApiError 503 (with Retry-After) when the K + queue places are taken. ``abandoned``: awaited once the slot
        is free; True (the client has gone) drops the call before it runs (raises ``Abandoned``). If the caller
        is cancelled, the thread still finishes before its slot is released, so at most K calls ever execute at
        once."""
        results, waited = await self.run_steps([lambda: fn(*args)], abandoned=abandoned)
        return results[0], waited

    async def run_steps(self, steps: list[Callable[[], T]],
                        abandoned: Callable[[], Awaitable[bool]] | None = None) -> tuple[list[T], float]:
        """Run ``steps`` (one plan each) in order, each in a worker thread with a slot taken for it alone and
        given back after it; one admission place for them all. Returns (results, seconds queued before the
        first step); ``abandoned`` as in :meth:`run`, checked before the first step."""
        if not steps:
            raise ValueError("run_steps needs at least one step")
        self._admit(1)
        results: list[T] = []
        first_wait = 0.0
        try:
            for i, step in enumerate(steps):
                self._waiting += 1
                waiting = True
                queued_at = time.perf_counter()
                try:
                    async with self._slots:  # FIFO: a later step queues behind the requests that came meanwhile
                        self._waiting -= 1
                        waiting = False
                        waited = time.perf_counter() - queued_at
                        if i == 0:
                            first_wait = waited
                            if abandoned is not None and waited >= ABANDON_CHECK_AFTER_S and await abandoned():
                                self.abandoned += 1
                                raise Abandoned(waited)
                        self._running += 1
                        try:
                            results.append(await anyio.to_thread.run_sync(step, limiter=self._threads))
                        finally:
                            self._running -= 1
                finally:
                    if waiting:  # cancelled while queued
                        self._waiting -= 1
        finally:
            self._admitted -= 1
        return results, first_wait
