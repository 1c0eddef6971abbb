"""The Ray task map: every job's result once, a killed worker's task retried, a session that shuts down only
what it started, and a missing Ray as one line naming the extra."""

from __future__ import annotations

import operator
import sys

import pytest

from canonnav.cluster import CRASH_ONCE_ENV, ray_get, ray_map, ray_session

pytestmark = pytest.mark.xdist_group("ray")  # beside the sim's Ray tests, never two local instances at once


def test_without_ray_the_error_names_the_extra(monkeypatch) -> None:
    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` raises ImportError
    with pytest.raises(ImportError, match=r'pip install -e "\.\[cluster\]"'):
        next(ray_map(operator.mul, [(2, 3)], "mul", "job", progress=False))
    with pytest.raises(ImportError, match=r"\[cluster\]"), ray_session():
        pass


@pytest.mark.slow
def test_ray_map_retries_a_killed_worker_and_yields_every_job_once(tmp_path, monkeypatch) -> None:
    ray = pytest.importorskip("ray")
    marker = tmp_path / "killed"
    monkeypatch.setenv(CRASH_ONCE_ENV, str(marker))  # the first task to start kills its worker process
    assert not ray.is_initialized()
    with ray_session() as session:
        assert session is ray and ray.is_initialized()
        jobs = [(i, i + 1) for i in range(4)]
        results = dict(ray_map(operator.mul, jobs, "mul", "job", progress=False))
        assert marker.exists(), "no worker died: the drill did not run"
        assert results == {i: i * (i + 1) for i in range(4)}
        assert ray_get(ray.put([1, 2])) == [1, 2]
        with ray_session():  # already connected: the inner session leaves the instance running
            pass
        assert ray.is_initialized()
    assert not ray.is_initialized()  # the instance this session started is shut down
