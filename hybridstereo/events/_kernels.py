"""Numba kernels of the event noise filters (one pass, O(1) work per event).

All kernels read the raw structured event array (:data:`EVENT_DTYPE`) and write
a preallocated boolean ``keep`` mask; the wrappers in ``_noise.py`` check the
arguments and build the filtered stream. Per-pixel memories start at
:data:`NEVER` ("this pixel has not fired yet").
"""

from __future__ import annotations

import numpy as np
from numba import njit

#: Last-timestamp value of a pixel that has not fired.
NEVER = np.iinfo(np.int64).min

_OPTS = dict(cache=True, nogil=True)


@njit(**_OPTS)
def refractory_keep(ev, width, height, refractory_us, from_kept, keep):
    """Drop an event if its pixel fired less than ``refractory_us`` before it.

    ``from_kept=False``: measured from the pixel's previous event, kept or not
    (dv-processing's RefractoryPeriodFilter). ``from_kept=True``: measured from
    the pixel's previous *kept* event (a rate limit of 1 / refractory_us).
    """
    last = np.full(width * height, NEVER, dtype=np.int64)
    for i in range(ev.shape[0]):
        e = ev[i]
        k = np.int64(e.y) * width + e.x
        ok = last[k] == NEVER or e.t - last[k] >= refractory_us
        keep[i] = ok
        if ok or not from_kept:
            last[k] = e.t


@njit(**_OPTS)
def background_activity_keep(ev, width, height, window_us, keep):
    """Keep an event if one of its 8 neighbours (not itself) fired within ``window_us``.

    A neighbour supports an event at t if its latest earlier event (in stream
    order, any polarity) has ``t - t_neighbour < window_us``. Every event, kept or
    not, updates its own pixel's memory afterwards.
    """
    last = np.full((height + 2, width + 2), NEVER, dtype=np.int64)  # 1-pixel border that never fires
    for i in range(ev.shape[0]):
        e = ev[i]
        t = e.t
        y = np.int64(e.y) + 1
        x = np.int64(e.x) + 1
        ok = False
        for dy in range(-1, 2):
            for dx in range(-1, 2):
                if dy == 0 and dx == 0:
                    continue
                tn = last[y + dy, x + dx]
                if tn != NEVER and t - tn < window_us:
                    ok = True
        keep[i] = ok
        last[y, x] = t


@njit(**_OPTS)
def pixel_counts(ev, width, height, out):
    """out: int64 [H, W]; events per pixel (both polarities)."""
    for i in range(ev.shape[0]):
        e = ev[i]
        out[e.y, e.x] += 1


@njit(**_OPTS)
def mask_keep(ev, drop, keep):
    """Keep events whose pixel is not marked in ``drop`` (uint8 [H, W])."""
    for i in range(ev.shape[0]):
        e = ev[i]
        keep[i] = drop[e.y, e.x] == 0
