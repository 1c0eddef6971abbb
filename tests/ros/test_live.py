"""The live core: the camera callback never waits for a plan, the newest frame wins, stale plans are dropped and
counted, a failing input is counted and the worker lives on."""

from __future__ import annotations

import threading
import time
from contextlib import contextmanager
from types import SimpleNamespace

import pytest

from canonnav.ros.adapter import AdapterError
from canonnav.ros.live import LiveCore


def _image(stamp_s: float):
    ns = int(stamp_s * 1e9)
    return SimpleNamespace(header=SimpleNamespace(stamp=SimpleNamespace(sec=ns // 10**9, nanosec=ns % 10**9),
                                                  frame_id="cam_optical"))


class SlowAdapter:
    """Plans only when released; records the stamps it planned on."""

    def __init__(self) -> None:
        self.release, self.started = threading.Event(), threading.Event()
        self.planned: list[int] = []

    def tf_ready(self, frame_id, stamp) -> bool:
        return True

    def plan(self, msg):
        self.started.set()
        assert self.release.wait(10)
        s = msg.header.stamp
        self.planned.append(s.sec * 10**9 + s.nanosec)
        return SimpleNamespace(stamp_ns=self.planned[-1])


@contextmanager
def running(core: LiveCore):
    """The core's worker thread, started and stopped."""
    core.start()
    try:
        yield core
    finally:
        core.stop()


def _wait(cond, timeout=10.0):
    deadline = time.monotonic() + timeout
    while not cond():
        assert time.monotonic() < deadline, "timed out"
        time.sleep(0.005)


def test_the_callback_returns_while_a_plan_runs_and_the_newest_frame_wins():
    adapter, published = SlowAdapter(), []
    with running(LiveCore(adapter, published.append, clock=lambda: 0, max_age_s=0.0)) as core:
        core.on_image(_image(1.0))
        assert adapter.started.wait(5)  # the worker is inside plan(), blocked
        done = threading.Event()

        def callbacks():
            for t in (1.1, 1.2, 1.3):
                core.on_image(_image(t))
            done.set()

        threading.Thread(target=callbacks, daemon=True).start()
        assert done.wait(5), "the camera callback waited for the plan"
        adapter.release.set()
        _wait(lambda: len(published) == 2)
        assert adapter.planned == [1_000_000_000, 1_300_000_000]  # 1.1 and 1.2 were replaced by 1.3
        assert (core.stats.images, core.stats.superseded, core.stats.plans) == (4, 2, 2)


def test_a_plan_older_than_max_age_is_dropped_and_counted():
    adapter = SlowAdapter()
    adapter.release.set()
    published = []
    now = {"ns": 0}
    core = LiveCore(adapter, published.append, clock=lambda: now["ns"], max_age_s=0.5)
    now["ns"] = 2_000_000_000
    assert core.step(_image(1.0), 1_000_000_000) is None  # done 1 s after its image
    assert core.step(_image(1.8), 1_800_000_000) is not None  # 0.2 s
    assert (core.stats.stale, core.stats.plans, len(published)) == (1, 1, 1)
    assert core.stats.latency_ms == [pytest.approx(200.0, abs=5.0)]


def test_a_missing_input_is_counted_and_the_worker_lives_on():
    class Failing(SlowAdapter):
        def plan(self, msg):
            if len(self.planned) == 0:
                self.planned.append(-1)
                raise AdapterError("camera_info", "no CameraInfo received")
            return super().plan(msg)

    adapter, published = Failing(), []
    adapter.release.set()
    with running(LiveCore(adapter, published.append, clock=lambda: 0, max_age_s=0.0)) as core:
        core.on_image(_image(1.0))
        _wait(lambda: core.stats.failed.get("camera_info") == 1)
        core.on_image(_image(2.0))
        _wait(lambda: len(published) == 1)


def test_the_rate_cap_skips_images_that_come_too_soon():
    adapter = SlowAdapter()
    adapter.release.set()
    published = []
    with running(LiveCore(adapter, published.append, clock=lambda: 0, rate_hz=2.0, max_age_s=0.0)) as core:
        for t in (1.0, 1.2, 1.4, 1.5, 1.7, 2.0):
            core.on_image(_image(t))
            _wait(lambda: core._slot is None)
        _wait(lambda: adapter.planned[-1:] == [2_000_000_000])
        assert adapter.planned == [1_000_000_000, 1_500_000_000, 2_000_000_000]


def test_bad_settings_are_refused():
    with pytest.raises(ValueError, match="rate_hz"):
        LiveCore(SlowAdapter(), print, clock=lambda: 0, rate_hz=-1.0)
