"""Bounded concurrency for plans: K run at once in worker threads, a short queue waits, the rest get 503.

Plans are CPU-bound (onnxruntime releases the GIL), so they run off the event loop in a dedicated
thread pool of K threads; health, metrics and NavDP resets keep answering while plans run. A request
that finds K running and the queue full is refused at once with ``503`` and ``Retry-After`` instead of
waiting an unbounded time.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import TypeVar

import anyio
import anyio.to_thread

from .errors import ApiError

__all__ = ["PlanLimiter"]

T = TypeVar("T")


class PlanLimiter:
    """Admission control for plans; all bookkeeping happens on the event loop (no locks needed)."""

    def __init__(self, max_running: int, max_queued: int, retry_after_s: int) -> None:
        if max_running < 1 or max_queued < 0:
            raise ValueError(f"need max_running >= 1 and max_queued >= 0, got {max_running}, {max_queued}")
        self.max_running, self.max_queued, self.retry_after_s = max_running, max_queued, retry_after_s
        self._slots = anyio.Semaphore(max_running)  # the K plan slots, FIFO
        self._threads = anyio.CapacityLimiter(max_running)  # our own worker threads, not starlette's pool
        self._admitted = 0  # running + queued
        self._running = 0
        self.rejected = 0

    @property
    def running(self) -> int:
        """Plans executing in a worker thread now."""
        return self._running

    @property
    def queued(self) -> int:
        """Admitted requests waiting for a worker thread."""
        return self._admitted - self._running

    def _admit(self) -> None:
        if self._admitted >= self.max_running + self.max_queued:
            self.rejected += 1
            raise ApiError(503, "overloaded",
                           f"{self._running} plans running and {self.queued} queued (limits "
                           f"{self.max_running} + {self.max_queued}); retry in {self.retry_after_s} s",
                           headers={"Retry-After": str(self.retry_after_s)})
        self._admitted += 1

    async def run(self, fn: Callable[..., T], *args: object) -> tuple[T, float]:
        """Run ``fn(*args)`` in a worker thread once a slot is free; returns (result, seconds queued).

        Raises ApiError 503 (with Retry-After) when K are running and the queue is full. If the
        caller is cancelled, the thread still finishes before its slot is released, so at most K
        plans ever execute at once.
        """
        self._admit()
        queued_at = time.perf_counter()
        try:
            async with self._slots:
                waited = time.perf_counter() - queued_at
                self._running += 1
                try:
                    result = await anyio.to_thread.run_sync(lambda: fn(*args), limiter=self._threads)
                finally:
                    self._running -= 1
        finally:
            self._admitted -= 1
        return result, waited
