"""Numba kernels of the event representations.

Every kernel works on the raw structured event array (``EVENT_DTYPE``, a
16-byte aligned record; reading the records directly is faster than copying the
strided ``x``/``y``/``p`` fields first, see ``benchmarks/representations.py``)
and on ``bounds``, an ``int64 [N, 2]`` array of ``[start, end)`` event indices,
one row per output bin. Outputs are preallocated by the caller.

Two drivers exist per accumulator:

* ``*_serial``: one thread, bins in turn (no parallel scheduling overhead);
* ``*_parallel(..., chunks, out)``: ``prange`` over ``N × chunks`` tasks. With
  ``chunks == 1`` each task is one bin written straight into its output slice
  (many bins); with ``chunks > 1`` each bin is split into ``chunks`` event
  ranges accumulated into private buffers, reduced afterwards (few, large bins).

All drivers give identical results for integer-valued outputs; float sums
(voxel grid) differ only by the rounding of the reduction order.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

#: Stored in last-timestamp maps where a pixel had no event.
NO_TIME = np.iinfo(np.int64).min

_OPTS = dict(cache=True, nogil=True)


@njit(**_OPTS)
def _task_range(bounds, task, chunks):
    """(bin, first event, end event) of one parallel task."""
    b = task // chunks
    c = task % chunks
    i0, i1 = bounds[b, 0], bounds[b, 1]
    step = (i1 - i0 + chunks - 1) // chunks
    a = min(i0 + c * step, i1)
    return b, a, min(a + step, i1)


@njit(**_OPTS)
def _n_buffers(nb, chunks):
    return nb * chunks if chunks > 1 else 0


# ----------------------------------------------------------------------------- counts
@njit(**_OPTS)
def _count_range(ev, i0, i1, dst):
    """dst: float32 [2, H, W]; add 1 at (p, y, x) for events i0..i1."""
    sub = ev[i0:i1]  # a slice: the loop index is known non-negative (no wraparound code)
    for i in range(sub.shape[0]):
        e = sub[i]
        dst[e.p, e.y, e.x] += np.float32(1.0)


@njit(**_OPTS)
def count_serial(ev, bounds, out):
    for b in range(bounds.shape[0]):
        _count_range(ev, bounds[b, 0], bounds[b, 1], out[b])


@njit(parallel=True, **_OPTS)
def count_parallel(ev, bounds, chunks, out):
    nb = bounds.shape[0]
    buf = np.zeros((_n_buffers(nb, chunks),) + out.shape[1:], dtype=np.float32)
    for task in prange(nb * chunks):
        b, a, e = _task_range(bounds, task, chunks)
        if chunks == 1:
            _count_range(ev, a, e, out[b])
        else:
            _count_range(ev, a, e, buf[task])
    if chunks > 1:
        flat_buf = buf.reshape((nb, chunks, -1))
        flat_out = out.reshape((nb, -1))
        for b in range(nb):
            for c in range(chunks):
                flat_out[b] += flat_buf[b, c]


# ----------------------------------------------------------------------------- presence
@njit(**_OPTS)
def _mark_range(ev, i0, i1, dst):
    """dst: uint8 [2, H, W]; set 1 at (p, y, x) for events i0..i1."""
    sub = ev[i0:i1]  # a slice: the loop index is known non-negative (no wraparound code)
    for i in range(sub.shape[0]):
        e = sub[i]
        dst[e.p, e.y, e.x] = 1


@njit(**_OPTS)
def mark_serial(ev, bounds, out):
    for b in range(bounds.shape[0]):
        _mark_range(ev, bounds[b, 0], bounds[b, 1], out[b])


@njit(parallel=True, **_OPTS)
def mark_parallel(ev, bounds, chunks, out):
    nb = bounds.shape[0]
    buf = np.zeros((_n_buffers(nb, chunks),) + out.shape[1:], dtype=np.uint8)
    for task in prange(nb * chunks):
        b, a, e = _task_range(bounds, task, chunks)
        if chunks == 1:
            _mark_range(ev, a, e, out[b])
        else:
            _mark_range(ev, a, e, buf[task])
    if chunks > 1:
        flat_buf = buf.reshape((nb, chunks, -1))
        flat_out = out.reshape((nb, -1))
        for b in range(nb):
            for c in range(chunks):
                flat_out[b] |= flat_buf[b, c]


@njit(**_OPTS)
def paper_from_marks(marks, table, out):
    """marks: uint8 [N, 2, H, W]; table: float32 [3 states, 3 channels]; out: float32 [N, 3, H, W].

    State 0 = no event (white), 1 = ON only (red), 2 = any OFF (blue; OFF overwrites ON).
    """
    nb, _, h, w = marks.shape
    for b in range(nb):
        for y in range(h):
            for x in range(w):
                state = 2 if marks[b, 0, y, x] else (1 if marks[b, 1, y, x] else 0)
                for c in range(3):
                    out[b, c, y, x] = table[state, c]


# ----------------------------------------------------------------------------- voxel grid
@njit(**_OPTS)
def _voxel_range(ev, i0, i1, start_us, window_us, signed, dst):
    """dst: float64 [B, H, W]; bilinear-in-time accumulation of events i0..i1."""
    nbins = dst.shape[0]
    scale = np.float64(nbins - 1)
    win = np.float64(window_us)
    sub = ev[i0:i1]  # a slice: the loop index is known non-negative (no wraparound code)
    for i in range(sub.shape[0]):
        e = sub[i]
        tn = scale * np.float64(e.t - start_us) / win
        k = np.int64(tn)
        frac = tn - np.float64(k)
        v = 1.0 if (e.p == 1 or not signed) else -1.0
        dst[k, e.y, e.x] += v * (1.0 - frac)
        if k + 1 < nbins:
            dst[k + 1, e.y, e.x] += v * frac


@njit(**_OPTS)
def _voxel_bin(ev, i0, i1, start_us, window_us, signed, dst):
    """One whole bin into dst float32 [B, H, W], accumulated in float64.

    The events are time-sorted, so their bin index k never decreases: only
    planes k and k + 1 are open at any time. They are kept interleaved per pixel
    (one cache line per event instead of two, 2·H·W float64 instead of B·H·W);
    when k moves on, plane k is complete and is stored. Per cell, the additions
    happen in event order, as in :func:`_voxel_range`.
    """
    nbins, h, w = dst.shape
    npx = h * w
    pair = np.zeros((npx, 2), dtype=np.float64)  # [:, 0] plane k0, [:, 1] plane k0 + 1
    flat = dst.reshape((nbins, npx))
    scale = np.float64(nbins - 1)
    win = np.float64(window_us)
    k0 = 0
    sub = ev[i0:i1]  # a slice: the loop index is known non-negative (no wraparound code)
    for i in range(sub.shape[0]):
        e = sub[i]
        tn = scale * np.float64(e.t - start_us) / win
        k = np.int64(tn)
        while k0 < k:
            for j in range(npx):
                flat[k0, j] = np.float32(pair[j, 0])
                pair[j, 0] = pair[j, 1]
                pair[j, 1] = 0.0
            k0 += 1
        frac = tn - np.float64(k)
        v = 1.0 if (e.p == 1 or not signed) else -1.0
        j = np.int64(e.y) * w + e.x
        pair[j, 0] += v * (1.0 - frac)
        pair[j, 1] += v * frac
    for j in range(npx):
        flat[k0, j] = np.float32(pair[j, 0])
        if k0 + 1 < nbins:
            flat[k0 + 1, j] = np.float32(pair[j, 1])


@njit(**_OPTS)
def voxel_serial(ev, bounds, starts_us, window_us, signed, out):
    for b in range(bounds.shape[0]):
        _voxel_bin(ev, bounds[b, 0], bounds[b, 1], starts_us[b], window_us[b], signed, out[b])


@njit(parallel=True, **_OPTS)
def voxel_parallel(ev, bounds, starts_us, window_us, signed, chunks, out):
    nb = bounds.shape[0]
    buf = np.zeros((_n_buffers(nb, chunks),) + out.shape[1:], dtype=np.float64)
    for task in prange(nb * chunks):
        b, a, e = _task_range(bounds, task, chunks)
        if chunks == 1:
            _voxel_bin(ev, a, e, starts_us[b], window_us[b], signed, out[b])
        else:
            _voxel_range(ev, a, e, starts_us[b], window_us[b], signed, buf[task])
    if chunks > 1:
        flat_buf = buf.reshape((nb, chunks, -1))
        flat_out = out.reshape((nb, -1))
        for b in range(nb):
            acc = flat_buf[b, 0].copy()
            for c in range(1, chunks):
                acc += flat_buf[b, c]
            for k in range(acc.size):
                flat_out[b, k] = np.float32(acc[k])


# ----------------------------------------------------------------------------- last timestamp
@njit(**_OPTS)
def _last_time_range(ev, i0, i1, dst):
    """dst: int64 [2, H, W] filled with NO_TIME; latest t per (p, y, x) (events are time-sorted)."""
    sub = ev[i0:i1]  # a slice: the loop index is known non-negative (no wraparound code)
    for i in range(sub.shape[0]):
        e = sub[i]
        dst[e.p, e.y, e.x] = e.t


@njit(**_OPTS)
def last_time_serial(ev, bounds, out):
    for b in range(bounds.shape[0]):
        _last_time_range(ev, bounds[b, 0], bounds[b, 1], out[b])


@njit(parallel=True, **_OPTS)
def last_time_parallel(ev, bounds, chunks, out):
    nb = bounds.shape[0]
    buf = np.full((_n_buffers(nb, chunks),) + out.shape[1:], NO_TIME, dtype=np.int64)
    for task in prange(nb * chunks):
        b, a, e = _task_range(bounds, task, chunks)
        if chunks == 1:
            _last_time_range(ev, a, e, out[b])
        else:
            _last_time_range(ev, a, e, buf[task])
    if chunks > 1:
        flat_buf = buf.reshape((nb, chunks, -1))
        flat_out = out.reshape((nb, -1))
        for b in range(nb):
            for c in range(chunks):
                np.maximum(flat_out[b], flat_buf[b, c], flat_out[b])


@njit(parallel=True, **_OPTS)
def decay_from_last_time(last, t_ref_us, tau_us, out):
    """out[b] = exp(-(t_ref[b] - last[b]) / tau) where last != NO_TIME, else 0 (float32)."""
    nb = last.shape[0]
    flat_last = last.reshape((nb, -1))
    flat_out = out.reshape((nb, -1))
    for b in prange(nb):
        t_ref = t_ref_us[b]
        for k in range(flat_last.shape[1]):
            t = flat_last[b, k]
            if t == NO_TIME:
                flat_out[b, k] = np.float32(0.0)
            else:
                flat_out[b, k] = np.float32(np.exp(-np.float64(t_ref - t) / tau_us))


@njit(**_OPTS)
def sae_from_last_time(last, out):
    """out: float64, NaN where no event, else the timestamp in µs."""
    nb = last.shape[0]
    flat_last = last.reshape((nb, -1))
    flat_out = out.reshape((nb, -1))
    for b in range(nb):
        for k in range(flat_last.shape[1]):
            t = flat_last[b, k]
            flat_out[b, k] = np.nan if t == NO_TIME else np.float64(t)


# ----------------------------------------------------------------------------- event stack
@njit(**_OPTS)
def _event_stack_bin(ev, i0, i1, dst):
    """dst: float32 [S, H, W], zero-filled.

    Stack k of a bin with n events holds, per pixel, the polarity (+1 ON, -1 OFF)
    of the newest event among the bin's last ceil(n / 2**k) events (0 if none).
    That newest event is the pixel's newest event of the whole bin whenever its
    rank (0 = newest event of the bin) is below ceil(n / 2**k), so one pass that
    records each pixel's newest event index answers all stacks.
    """
    nstacks, h, w = dst.shape
    n = i1 - i0
    newest = np.full((h, w), -1, dtype=np.int64)
    sub = ev[i0:i1]  # a slice: the loop index is known non-negative (no wraparound code)
    for i in range(sub.shape[0]):
        e = sub[i]
        newest[e.y, e.x] = i
    for y in range(h):
        for x in range(w):
            j = newest[y, x]
            if j < 0:
                continue
            rank = n - 1 - j  # j indexes sub
            v = np.float32(1.0) if sub[j].p == 1 else np.float32(-1.0)
            for k in range(nstacks):
                n_k = (n + (np.int64(1) << k) - 1) >> k
                if rank < n_k:
                    dst[k, y, x] = v


@njit(**_OPTS)
def event_stack_serial(ev, bounds, out):
    for b in range(bounds.shape[0]):
        _event_stack_bin(ev, bounds[b, 0], bounds[b, 1], out[b])


@njit(parallel=True, **_OPTS)
def event_stack_parallel(ev, bounds, out):
    for b in prange(bounds.shape[0]):
        _event_stack_bin(ev, bounds[b, 0], bounds[b, 1], out[b])
