"""Slow, plain-NumPy references of every representation (used by the tests).

Each function takes the same ``(events, bounds, ...)`` as the kernels — a
structured event array and ``[N, 2]`` index bounds — loops over bins in
Python and uses only simple, order-defined NumPy operations
(``np.bincount``, ``np.add.at``, ``np.unique``), so it is an independent
statement of each definition.
"""

from __future__ import annotations

import numpy as np


def count_image(events, bounds, height, width):
    out = np.zeros((len(bounds), 2, height, width), dtype=np.float32)
    for b, (i0, i1) in enumerate(bounds):
        ev = events[i0:i1]
        flat = (ev["p"].astype(np.int64) * height + ev["y"]) * width + ev["x"]
        out[b] = np.bincount(flat, minlength=2 * height * width).reshape(2, height, width)
    return out


def binary_image(events, bounds, height, width):
    return (count_image(events, bounds, height, width) > 0).astype(np.float32)


def paper_image(events, bounds, height, width, mean, std, normalize):
    out = np.empty((len(bounds), 3, height, width), dtype=np.float32)
    for b, (i0, i1) in enumerate(bounds):
        ev = events[i0:i1]
        img = np.full((height, width, 3), 255.0)
        on = ev[ev["p"] == 1]
        off = ev[ev["p"] == 0]
        img[on["y"], on["x"]] = (255.0, 0.0, 0.0)
        img[off["y"], off["x"]] = (0.0, 0.0, 255.0)  # OFF drawn last: overwrites ON
        img = img / 255.0
        if normalize:
            img = (img - np.asarray(mean)) / np.asarray(std)
        out[b] = img.transpose(2, 0, 1)
    return out


def voxel_grid(events, bounds, starts_us, windows_us, height, width, num_bins, signed):
    out = np.zeros((len(bounds), num_bins, height, width), dtype=np.float32)
    for b, (i0, i1) in enumerate(bounds):
        ev = events[i0:i1]
        acc = np.zeros(num_bins * height * width)
        tn = np.float64(num_bins - 1) * (ev["t"] - starts_us[b]).astype(np.float64) / np.float64(windows_us[b])
        k = tn.astype(np.int64)
        frac = tn - k
        v = np.where(ev["p"] == 1, 1.0, -1.0) if signed else np.ones(len(ev))
        pix = ev["y"].astype(np.int64) * width + ev["x"]
        np.add.at(acc, k * height * width + pix, v * (1.0 - frac))
        upper = k + 1 < num_bins
        np.add.at(acc, (k[upper] + 1) * height * width + pix[upper], (v * frac)[upper])
        out[b] = acc.reshape(num_bins, height, width)
    return out


def _last_times(ev, height, width):
    """float64 [2, H, W]: latest timestamp per polarity and pixel, NaN where none."""
    last = np.full((2, height, width), np.nan)
    for p in (0, 1):
        e = ev[ev["p"] == p]
        pix = e["y"].astype(np.int64) * width + e["x"]
        # first occurrence in the reversed (newest-first) order = the newest event
        uniq, first = np.unique(pix[::-1], return_index=True)
        last[p].reshape(-1)[uniq] = e["t"][::-1][first]
    return last


def surface_of_active_events(events, bounds, height, width):
    out = np.empty((len(bounds), 2, height, width), dtype=np.float64)
    for b, (i0, i1) in enumerate(bounds):
        out[b] = _last_times(events[i0:i1], height, width)
    return out


def time_surface(events, bounds, t_ref_us, tau_us, height, width):
    out = np.empty((len(bounds), 2, height, width), dtype=np.float32)
    for b, (i0, i1) in enumerate(bounds):
        last = _last_times(events[i0:i1], height, width)
        out[b] = np.where(np.isnan(last), 0.0, np.exp(-(t_ref_us[b] - last) / tau_us))
    return out


def event_stack(events, bounds, height, width, num_stacks):
    out = np.zeros((len(bounds), num_stacks, height, width), dtype=np.float32)
    for b, (i0, i1) in enumerate(bounds):
        n = i1 - i0
        for k in range(num_stacks):
            n_k = -(-n // 2**k)  # ceil(n / 2**k)
            ev = events[i1 - n_k:i1]
            pix = ev["y"].astype(np.int64) * width + ev["x"]
            uniq, first = np.unique(pix[::-1], return_index=True)
            newest_p = ev["p"][::-1][first]
            out[b, k].reshape(-1)[uniq] = np.where(newest_p == 1, 1.0, -1.0)
    return out
