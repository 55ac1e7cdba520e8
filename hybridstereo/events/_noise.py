"""Event noise filters: refractory period, background activity, hot pixels.

Each filter returns a new :class:`EventStream` (the input is untouched) and
costs O(1) per event plus O(H·W) memory. The Numba kernels (``_kernels.py``)
are imported on first use, so ``import hybridstereo`` does not load Numba.
"""

from __future__ import annotations

import numpy as np

from .._errors import EventFormatError, ShapeError
from ._stream import EventStream

_REFRACTORY_MODES = ("last_event", "last_kept")


def _kernels():
    from . import _kernels

    return _kernels


def _check_stream(stream) -> EventStream:
    if not isinstance(stream, EventStream):
        raise EventFormatError(f"stream: expected an EventStream, found {type(stream).__name__}")
    return stream


def _check_duration(name: str, value) -> int:
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        raise EventFormatError(f"{name}: expected an integer number of µs, found {value!r}")
    if value <= 0:
        raise EventFormatError(f"{name}: expected a positive duration in µs, found {value}")
    return int(value)


def _apply(stream: EventStream, keep: np.ndarray) -> EventStream:
    return EventStream._wrap(stream.events[keep], stream.width, stream.height)


def refractory_filter(stream, *, refractory_us, measure_from="last_event") -> EventStream:
    """Drop events that follow an event of the same pixel within the refractory period.

    An event at pixel (x, y) and time t survives if the pixel has not fired
    before, or ``t - t_prev >= refractory_us``; both polarities share the pixel.

    Parameters
    ----------
    stream : EventStream
    refractory_us : int
        Refractory period in µs (> 0).
    measure_from : {"last_event", "last_kept"}
        ``"last_event"`` (default): ``t_prev`` is the pixel's previous event,
        whether or not it was kept — the rule of dv-processing's
        ``RefractoryPeriodFilter``; a pixel that keeps firing faster than the
        period stays silent. ``"last_kept"``: ``t_prev`` is the previous *kept*
        event, which limits every pixel to one event per period (Delbruck et al.,
        "Feedback control of event cameras").

    Returns
    -------
    filtered : EventStream
    """
    _check_stream(stream)
    period = _check_duration("refractory_us", refractory_us)
    if measure_from not in _REFRACTORY_MODES:
        raise EventFormatError(f"measure_from: expected one of {_REFRACTORY_MODES}, found {measure_from!r}")
    keep = np.empty(len(stream), dtype=np.bool_)
    _kernels().refractory_keep(stream.events, stream.width, stream.height, period, measure_from == "last_kept", keep)
    return _apply(stream, keep)


def background_activity_filter(stream, *, time_window_us) -> EventStream:
    """Keep events supported by a recent event of a neighbouring pixel.

    An event at (x, y, t) survives if at least one of its 8 neighbours (the
    pixel itself excluded; neighbours outside the sensor never fire) has its
    latest earlier event — any polarity, kept or not, earlier in stream order,
    so equal timestamps count — at ``t_n`` with ``t - t_n < time_window_us``.
    This is the rule of dv-processing's ``BackgroundActivityNoiseFilter``, except
    that dv-processing initialises every pixel as having fired at t = 0 (so on
    its side events with ``t < time_window_us`` are kept without support); here
    a pixel that never fired supports nothing.

    Parameters
    ----------
    stream : EventStream
    time_window_us : int
        Support window in µs (> 0); dv-processing's default is 2000.

    Returns
    -------
    filtered : EventStream
    """
    _check_stream(stream)
    window = _check_duration("time_window_us", time_window_us)
    keep = np.empty(len(stream), dtype=np.bool_)
    _kernels().background_activity_keep(stream.events, stream.width, stream.height, window, keep)
    return _apply(stream, keep)


def detect_hot_pixels(stream, *, factor=10.0, min_events=10) -> np.ndarray:
    """Pixels whose event count is far above that of a typical active pixel.

    A pixel is hot when its count (both polarities) is at least ``min_events``
    and above ``factor`` × the median count over the pixels that fired at least
    once (the median over all pixels is 0 for sparse scenes).

    Parameters
    ----------
    stream : EventStream
    factor : float
        Multiple of the median active-pixel count (> 1).
    min_events : int
        Smallest count a hot pixel can have (≥ 1), so short recordings with
        a median of 1 do not flag every pixel with two events.

    Returns
    -------
    hot : ndarray, shape (H, W), bool
    """
    _check_stream(stream)
    if isinstance(factor, bool) or not isinstance(factor, (int, float, np.integer, np.floating)) \
            or not np.isfinite(factor) or factor <= 1:
        raise EventFormatError(f"factor: expected a number > 1, found {factor!r}")
    if isinstance(min_events, bool) or not isinstance(min_events, (int, np.integer)) or min_events < 1:
        raise EventFormatError(f"min_events: expected an integer >= 1, found {min_events!r}")
    counts = np.zeros(stream.shape, dtype=np.int64)
    _kernels().pixel_counts(stream.events, stream.width, stream.height, counts)
    active = counts[counts > 0]
    if active.size == 0:
        return np.zeros(stream.shape, dtype=bool)
    return (counts >= min_events) & (counts > float(factor) * np.median(active))


def hot_pixel_filter(stream, *, mask=None, factor=10.0, min_events=10) -> EventStream:
    """Drop every event of hot pixels.

    Parameters
    ----------
    stream : EventStream
    mask : array_like of bool, shape (H, W), optional
        True marks a hot pixel (e.g. learnt once from a calibration recording).
        Without it the hot pixels are detected from ``stream`` itself with
        :func:`detect_hot_pixels` (``factor``, ``min_events``).

    Returns
    -------
    filtered : EventStream
    """
    _check_stream(stream)
    if mask is None:
        hot = detect_hot_pixels(stream, factor=factor, min_events=min_events)
    else:
        hot = np.asarray(mask)
        if hot.shape != stream.shape:
            raise ShapeError(f"mask: expected shape (H, W) = {stream.shape}, found {hot.shape}")
        if hot.dtype != np.bool_:
            raise ShapeError(f"mask: expected a bool array (True = hot pixel), found dtype {hot.dtype}")
    keep = np.empty(len(stream), dtype=np.bool_)
    _kernels().mask_keep(stream.events, np.ascontiguousarray(hot, dtype=np.uint8), keep)
    return _apply(stream, keep)
