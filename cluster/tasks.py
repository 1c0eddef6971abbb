"""A Ray session and a task map that retries a task whose worker died (extra ``[cluster]``).

:func:`ray_map` runs ``fn(*job)`` per job as a Ray task, retried when its worker process dies (a crash, a
lost node, a kill), and yields results as they finish, with a progress bar and an ETA. Ray is imported inside
the functions, so the module imports without it; a missing install is one line naming the extra.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Callable, Iterator
from typing import Any

__all__ = ["CRASH_ONCE_ENV", "MAX_RETRIES", "ray_get", "ray_map", "ray_session"]

MAX_RETRIES = 3
"""Times Ray reruns a task whose worker died (a crash, a lost node, a kill)."""
CRASH_ONCE_ENV = "CANONNAV_RAY_CRASH_ONCE"
"""Fault drill: a worker whose environment names a file that does not exist yet creates it and kills its own
process (``os._exit``) before running its case, once per file; Ray must retry the case elsewhere."""


def _ray():
    try:
        import ray
    except ImportError:
        raise ImportError('--ray needs Ray: pip install -e ".[cluster]"') from None
    return ray


@contextlib.contextmanager
def ray_session(address: str | None = None) -> Iterator[Any]:
    """Connect to Ray at ``address`` (None: start a local instance on this machine's cores); shut down only
    an instance this call started. Yields the ``ray`` module."""
    ray = _ray()
    started = False
    if not ray.is_initialized():
        env = {"env_vars": {k: v for k, v in os.environ.items() if k in (CRASH_ONCE_ENV, "MUJOCO_GL")}}
        kwargs: dict[str, Any] = {"address": address, "runtime_env": env, "log_to_driver": False}
        if address is None:
            kwargs.update(num_cpus=os.cpu_count() or 1, include_dashboard=False)
        ray.init(**kwargs)
        started = True
    try:
        yield ray
    finally:
        if started:
            ray.shutdown()


def _crash_drill() -> None:
    marker = os.environ.get(CRASH_ONCE_ENV)
    if marker:
        try:
            with open(marker, "x"):
                pass
        except FileExistsError:
            return
        os._exit(137)  # as a SIGKILL would leave it: no cleanup, no result


def ray_map(fn: Callable[..., Any], jobs: list[tuple], desc: str, unit: str,
            weight: Callable[[Any], int] = lambda _: 1, total: int | None = None, progress: bool = True,
            num_cpus: float = 1.0) -> Iterator[tuple[int, Any]]:
    """Run ``fn(*job)`` for every job as a Ray task (retried when its worker dies) and yield (job index,
    result) as they finish, with a progress bar (``weight(result)`` units each, ETA) over ``total`` units."""
    from tqdm import tqdm

    ray = _ray()
    task = ray.remote(num_cpus=num_cpus, max_retries=MAX_RETRIES, retry_exceptions=False)(_drilled(fn))
    pending = {task.remote(*job): i for i, job in enumerate(jobs)}
    with tqdm(total=total if total is not None else len(jobs), desc=desc, unit=unit, disable=not progress) as bar:
        while pending:
            done, _ = ray.wait(list(pending), num_returns=1)
            for ref in done:
                result = ray.get(ref)
                bar.update(weight(result))
                yield pending.pop(ref), result


def _drilled(fn: Callable[..., Any]) -> Callable[..., Any]:
    def run(*args: Any) -> Any:
        _crash_drill()
        return fn(*args)

    run.__name__ = run.__qualname__ = getattr(fn, "__name__", "task")
    return run


def ray_get(ref: Any) -> Any:
    """``ray.get(ref)`` (inside a task: an object the driver put in the object store)."""
    return _ray().get(ref)
