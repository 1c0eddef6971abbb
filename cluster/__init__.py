"""Scaling out on Ray (extra ``[cluster]``): a session and a task map, for whichever package has units to shard.

``canonnav sim generate --ray`` (one task per world), ``canonnav labels --ray`` (one per shard) and
``canonnav sim eval --ray`` (one per benchmark case, ``canonnav.sim.cluster``) run their units through
:func:`ray_map`. Imports nothing of the project, and Ray only inside the functions: the package imports
without the extra.
"""

from .tasks import CRASH_ONCE_ENV, MAX_RETRIES, ray_get, ray_map, ray_session

__all__ = ["CRASH_ONCE_ENV", "MAX_RETRIES", "ray_get", "ray_map", "ray_session"]
