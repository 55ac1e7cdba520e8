"""Numba kernels of geometry, each beside the plain NumPy reference the tests compare with."""

from __future__ import annotations

import numba
import numpy as np


@numba.njit(cache=True, nogil=True)
def remap_events_kernel(events, table, width, out):  # pragma: no cover - compiled
    """Apply a packed forward table to events, keeping their order; returns the number kept.

    ``events`` and ``out`` are arrays of ``EVENT_DTYPE`` (``out`` at least as long);
    ``table[y * width + x]`` is ``(ry << 16) | rx`` of the rectified pixel, or -1
    when the raw pixel leaves the rectified image.
    """
    k = 0
    for i in range(events.shape[0]):
        j = table[np.int64(events[i].y) * width + np.int64(events[i].x)]
        if j >= 0:
            out[k] = events[i]
            out[k].x = j & 0xFFFF
            out[k].y = j >> 16
            k += 1
    return k


def remap_events_reference(events: np.ndarray, table: np.ndarray, width: int) -> np.ndarray:
    """NumPy reference of the remap behind :class:`EventRectifier`: returns the kept, remapped events (a new array).

    ``events`` is an array of ``EVENT_DTYPE``; ``table`` a packed forward table such as
    :attr:`EventRectifier.table` (``table[y * width + x]`` is ``(ry << 16) | rx``, or -1 where the raw pixel
    leaves the rectified image); ``width`` the raw sensor width. The kept events stay in input order.
    """
    j = table[events["y"].astype(np.int64) * width + events["x"].astype(np.int64)]
    keep = j >= 0
    out = events[keep].copy()
    out["x"] = (j[keep] & 0xFFFF).astype(np.uint16)
    out["y"] = (j[keep] >> 16).astype(np.uint16)
    return out
