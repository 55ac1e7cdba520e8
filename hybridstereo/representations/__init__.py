"""Event representations (DESIGN §2, §6): images, voxel grids, surfaces, stacks.

Each function takes an :class:`~hybridstereo.events.EventStream`. Alone, the
stream is one window; with ``times_us=`` and ``window_us=`` the result gets a
leading N axis with one bin ``[times_us[k] - window_us, times_us[k])`` per label
time, all computed in one Numba call. Numba kernels live in ``_kernels.py``,
their plain-NumPy references in ``_reference.py``.
"""

from ._bins import RepresentationError
from ._channels import normalize_to_uint8, to_single_channel
from ._representations import (
    IMAGENET_MEAN,
    IMAGENET_STD,
    binary_image,
    count_image,
    event_stack,
    paper_image,
    surface_of_active_events,
    time_surface,
    voxel_grid,
)

__all__ = [
    "IMAGENET_MEAN",
    "IMAGENET_STD",
    "RepresentationError",
    "binary_image",
    "count_image",
    "event_stack",
    "normalize_to_uint8",
    "paper_image",
    "surface_of_active_events",
    "time_surface",
    "to_single_channel",
    "voxel_grid",
]
