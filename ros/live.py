"""The live node's core, the same under ROS 1 and ROS 2: latest frame wins, plans on a worker thread, stale plans
dropped.

The camera callback only puts the message in a one-slot mailbox (``on_image``) and returns: it never waits for a
plan. A worker thread takes the newest image, plans on it through the ``PlanningAdapter`` (which builds the
camera, goal and previous path under its lock, then plans without it, so TF and odometry keep flowing) and hands
the result to ``publish``; an image replaced in the mailbox before the worker took it is counted ``superseded``,
and a plan that finishes more than ``max_age_s`` after its image's stamp (by ``clock``, the node's ROS clock) is
dropped and counted ``stale``. ``rate_hz`` caps the plans per second (0: as fast as the planner goes).
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from canonnav.runtime import InputError

from .adapter import AdapterError, PlanningAdapter, PlanResult
from .kit import MessageKit, stamp_ns
from .messages import annotated_image, plan_markers, plan_path, rgb_to_image

__all__ = ["LiveCore", "LiveStats", "plan_publisher"]

log = logging.getLogger(__name__)


def plan_publisher(kit: MessageKit, adapter: PlanningAdapter, path_pub: Any, markers_pub: Any,
                   image_pub: Any | None) -> Callable[[PlanResult], None]:
    """The ``publish`` of a node: the plan as ``nav_msgs/Path``, its ``MarkerArray`` and (with ``image_pub``) the
    annotated image, stamped (the image's stamp, the base frame); ``*_pub`` have ``publish(msg)``."""
    unknown_q = adapter.planner.manifest.traversability["out_of_view_value"]

    def publish(result: PlanResult) -> None:
        header = kit.new("std_msgs/msg/Header", stamp=kit.time(result.stamp_ns), frame_id=adapter.base_frame)
        path_pub.publish(plan_path(kit, header, result.plan.path))
        markers_pub.publish(plan_markers(kit, header, result.plan, unknown_q))
        if image_pub is not None:
            picture = annotated_image(result.plan, result.image, result.camera, unknown_q)
            image_pub.publish(rgb_to_image(kit, header, picture))

    return publish


@dataclass
class LiveStats:
    images: int = 0
    plans: int = 0
    superseded: int = 0  # replaced in the mailbox before a plan took them
    stale: int = 0  # planned, but older than max_age_s when done: not published
    failed: dict[str, int] = field(default_factory=dict)  # AdapterError.what / "camera" -> count
    latency_ms: list[float] = field(default_factory=list)  # image stamp -> publication, node clock


class LiveCore:
    """Args:
        adapter: the planning adapter (fed by the node's other callbacks).
        publish: called with each fresh ``PlanResult`` on the worker thread.
        clock: now in ns on the node's ROS clock (sim time when ``use_sim_time``).
        rate_hz: at most this many plans per second of the clock (0: no cap).
        max_age_s: drop a plan whose image is older than this when it is done (0: never drop).
        tf_wait_s: how long (wall clock) to wait for TF to reach an image's stamp before planning with what
            there is (the buffer's tolerance then applies).
    """

    def __init__(self, adapter: PlanningAdapter, publish: Callable[[PlanResult], None], clock: Callable[[], int],
                 rate_hz: float = 0.0, max_age_s: float = 0.5, tf_wait_s: float = 0.1) -> None:
        if not rate_hz >= 0.0 or not max_age_s >= 0.0:
            raise ValueError(f"rate_hz and max_age_s must be >= 0, got {rate_hz!r}, {max_age_s!r}")
        self.adapter, self.publish, self.clock = adapter, publish, clock
        self.rate_hz, self.max_age_s, self.tf_wait_s = rate_hz, max_age_s, tf_wait_s
        self.stats = LiveStats()
        self._slot: Any = None
        self._cond = threading.Condition()
        self._stop = False
        self._last_plan_ns: int | None = None
        self._thread = threading.Thread(target=self._work, name="canonnav-planner", daemon=True)

    def start(self) -> LiveCore:
        self._thread.start()
        return self

    def stop(self, timeout_s: float = 5.0) -> None:
        with self._cond:
            self._stop = True
            self._cond.notify_all()
        self._thread.join(timeout_s)

    def on_image(self, msg: Any) -> None:
        """The camera callback: the newest image replaces any waiting one; returns at once."""
        with self._cond:
            self.stats.images += 1
            if self._slot is not None:
                self.stats.superseded += 1
            self._slot = msg
            self._cond.notify()

    def _take(self) -> Any:
        with self._cond:
            while self._slot is None and not self._stop:
                self._cond.wait(0.5)
            msg, self._slot = self._slot, None
            return msg

    def _work(self) -> None:
        while True:
            msg = self._take()
            if msg is None:
                return
            stamp = stamp_ns(msg.header.stamp)
            if self.rate_hz and self._last_plan_ns is not None and stamp - self._last_plan_ns < 1e9 / self.rate_hz:
                continue  # not due yet: the rate cap (a newer image will come)
            self.step(msg, stamp)

    def step(self, msg: Any, stamp: int) -> PlanResult | None:
        """Plan on one image and publish it unless stale (the worker's body; public for tests)."""
        deadline = time.monotonic() + self.tf_wait_s
        while not self.adapter.tf_ready(msg.header.frame_id, stamp) and time.monotonic() < deadline:
            time.sleep(0.002)
        try:
            result = self.adapter.plan(msg)
        except (AdapterError, InputError) as exc:
            what = exc.what if isinstance(exc, AdapterError) else "camera"
            if what not in self.stats.failed:
                log.warning("cannot plan: %s", exc)
            self.stats.failed[what] = self.stats.failed.get(what, 0) + 1
            return None
        except Exception:  # a planner failure must not kill the worker: log it, keep the node alive
            log.exception("planning failed")
            self.stats.failed["planner"] = self.stats.failed.get("planner", 0) + 1
            return None
        self._last_plan_ns = stamp
        age_s = (self.clock() - stamp) / 1e9
        if self.max_age_s and age_s > self.max_age_s:
            self.stats.stale += 1
            log.warning("dropped a plan %.3f s older than its image (max_age_s %.3f)", age_s, self.max_age_s)
            return None
        t0 = time.perf_counter()
        try:
            self.publish(result)
        except Exception:  # a publisher failure must not kill the worker either
            log.exception("publishing a plan failed")
            self.stats.failed["publish"] = self.stats.failed.get("publish", 0) + 1
            return None
        self.stats.plans += 1
        self.stats.latency_ms.append(max(age_s, 0.0) * 1e3 + (time.perf_counter() - t0) * 1e3)
        return result
