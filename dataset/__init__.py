"""The ``canonnav-dataset`` v2 format (v1 still reads): image-goal-trajectory demonstrations, no torch.

Written by ``canonnav sim generate`` (or a converter of real logs), checked by ``canonnav validate`` and read by
``canonnav labels`` / ``train`` / ``evaluate``. numpy, OpenCV and ``canonnav.runtime`` only, so the simulator
and any data tooling can use it without the training extra. The layout is documented in
``canonnav.dataset.format``.
"""

from .format import (
    FORMAT_NAME,
    FORMAT_VERSION,
    READABLE_VERSIONS,
    DatasetIndex,
    Footprint,
    Sample,
    Shard,
    camera_from_fields,
    camera_from_sample,
    open_dataset,
    write_index,
    write_shard,
)
from .waypoints import resample_waypoints

__all__ = ["FORMAT_NAME", "FORMAT_VERSION", "READABLE_VERSIONS", "DatasetIndex", "Footprint", "Sample", "Shard",
           "camera_from_fields", "camera_from_sample", "open_dataset", "resample_waypoints", "write_index",
           "write_shard"]
