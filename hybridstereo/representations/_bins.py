"""Argument checks shared by the representations: the stream and its bins."""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from .._errors import EventFormatError
from ..events import EventStream


class RepresentationError(EventFormatError):
    """A representation argument (bins, window, τ, channel count …) that is not valid."""


@dataclass(frozen=True)
class Bins:
    """Where each output bin takes its events from.

    Attributes
    ----------
    bounds : ndarray, shape (N, 2), int64
        ``[start, end)`` event indices per bin.
    starts_us, windows_us, ends_us : ndarray, shape (N,), int64
        Half-open time window ``[start, start + window)`` of each bin, ``end = start + window``.
    batched : bool
        ``times_us`` was a 1-D array: outputs keep the leading N axis. A scalar ``times_us``
        (one bin) never adds it (the package's one shape rule, as in the matchers and ``predict``).
    """

    bounds: np.ndarray
    starts_us: np.ndarray
    windows_us: np.ndarray
    ends_us: np.ndarray
    batched: bool


def check_stream(stream) -> EventStream:
    if not isinstance(stream, EventStream):
        raise RepresentationError(
            f"stream: expected an EventStream, found {type(stream).__name__}; "
            "build one with EventStream.from_arrays(x=, y=, t=, p=, width=, height=)"
        )
    return stream


def check_int(name: str, value, *, minimum: int, maximum: int | None = None) -> int:
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        raise RepresentationError(f"{name}: expected an integer, found {value!r} ({type(value).__name__})")
    value = int(value)
    if value < minimum or (maximum is not None and value > maximum):
        rng = f"[{minimum}, {maximum}]" if maximum is not None else f">= {minimum}"
        raise RepresentationError(f"{name}: expected an integer {rng}, found {value}")
    return value


def check_positive_float(name: str, value) -> float:
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise RepresentationError(f"{name}: expected a positive number, found {value!r}")
    value = float(value)
    if not np.isfinite(value) or value <= 0:
        raise RepresentationError(f"{name}: expected a positive finite number, found {value}")
    return value


def _times_array(times_us) -> np.ndarray:
    arr = np.asarray(times_us)
    if arr.ndim > 1:
        raise RepresentationError(f"times_us: expected a scalar or a 1-D array of bin end times (µs), found shape {arr.shape}")
    arr = np.atleast_1d(arr)
    if arr.dtype.kind in "iu":
        return arr.astype(np.int64)
    if arr.dtype.kind == "f" and np.all(np.isfinite(arr)) and np.all(arr == np.round(arr)):
        return arr.astype(np.int64)
    raise RepresentationError(f"times_us: expected integer µs, found dtype {arr.dtype} (values {arr[:3]!r}…)")


def resolve_bins(stream: EventStream, times_us, window_us) -> Bins:
    """Bins of a call: the whole stream, or the bins ending at ``times_us``.

    Without ``times_us`` the stream is one window ``[t_first, t_last + 1)`` µs
    (the smallest half-open window holding every event; ``[0, 1)`` when empty).
    With it, bin k is ``[times_us[k] - window_us, times_us[k])`` (DESIGN §2).
    """
    if times_us is None:
        if window_us is not None:
            raise RepresentationError("window_us: given without times_us; pass both to get bins ending at times_us")
        n = len(stream)
        start = int(stream.t[0]) if n else 0
        window = int(stream.t[-1]) - start + 1 if n else 1
        return Bins(
            bounds=np.array([[0, n]], dtype=np.int64),
            starts_us=np.array([start], dtype=np.int64),
            windows_us=np.array([window], dtype=np.int64),
            ends_us=np.array([start + window], dtype=np.int64),
            batched=False,
        )
    if window_us is None:
        raise RepresentationError("window_us: required with times_us (the length of each bin in µs)")
    batched = np.ndim(times_us) > 0
    window = check_int("window_us", window_us, minimum=1)
    ends = _times_array(times_us)
    bounds = np.ascontiguousarray(stream.bin_bounds(ends, window), dtype=np.int64)
    return Bins(
        bounds=bounds,
        starts_us=ends - window,
        windows_us=np.full(ends.shape, window, dtype=np.int64),
        ends_us=ends,
        batched=batched,
    )


def plan(n_bins: int, n_events: int) -> int:
    """How to spread the work over Numba's threads.

    Returns 0 for the serial driver (one thread, or one small bin), 1 for one
    thread per bin (at least as many bins as threads, or few events), else the
    number of event chunks each bin is split into.
    """
    threads = numba.get_num_threads()
    small = n_events < 65536
    if threads <= 1 or (n_bins <= 1 and small):
        return 0
    if n_bins >= threads or small:
        return 1
    return max(2, threads // n_bins)


def finish(out: np.ndarray, bins: Bins) -> np.ndarray:
    """Drop the leading bin axis of an unbatched call."""
    return out if bins.batched else out[0]
