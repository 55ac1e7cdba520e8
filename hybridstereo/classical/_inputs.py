"""Input handling shared by the classical matchers: bins from arrays or event streams."""

from __future__ import annotations

import numpy as np

from .._errors import EventFormatError, ShapeError
from ..events import EventStream

REPRESENTATIONS = ("count", "binary", "time_surface")


class ClassicalError(ValueError):
    """A setting of the classical track that is out of range or of the wrong kind."""


def check_choice(name: str, value, choices) -> str:
    if value not in choices:
        raise ClassicalError(f"{name}: expected one of {tuple(choices)}, found {value!r}")
    return value


def check_int(name: str, value, *, minimum: int, maximum: int | None = None) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise ClassicalError(f"{name}: expected an integer, found {value!r}")
    if value < minimum or (maximum is not None and value > maximum):
        hi = "" if maximum is None else f", <= {maximum}"
        raise ClassicalError(f"{name}: expected an integer >= {minimum}{hi}, found {value}")
    return int(value)


def check_float(name: str, value, *, minimum: float, maximum: float | None = None,
                open_min: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ClassicalError(f"{name}: expected a number, found {value!r}")
    v = float(value)
    low_bad = v <= minimum if open_min else v < minimum
    if not np.isfinite(v) or low_bad or (maximum is not None and v > maximum):
        lo = f"> {minimum}" if open_min else f">= {minimum}"
        hi = "" if maximum is None else f" and <= {maximum}"
        raise ClassicalError(f"{name}: expected a finite number {lo}{hi}, found {value!r}")
    return v


def _to_uint8(frames: np.ndarray) -> np.ndarray:
    from ..representations import normalize_to_uint8

    return normalize_to_uint8(frames)


def _stream_bins(name: str, stream: EventStream, times_us, window_us, representation: str) -> np.ndarray:
    from .. import representations as rep

    if times_us is None or window_us is None:
        raise EventFormatError(f"{name}: an EventStream needs times_us= and window_us= (bin end times and length, µs)")
    if representation == "count":
        img = rep.to_single_channel(rep.count_image(stream, times_us=times_us, window_us=window_us), mode="sum")
    elif representation == "binary":
        img = rep.to_single_channel(rep.binary_image(stream, times_us=times_us, window_us=window_us), mode="max")
    else:
        surface = rep.time_surface(stream, tau_us=float(window_us) / 3.0, times_us=times_us, window_us=window_us)
        img = rep.to_single_channel(surface, mode="max")
    return img


def bins_as_uint8(left, right, *, times_us=None, window_us=None, representation="count"):
    """Matching pairs of uint8 bins from arrays or event streams.

    Parameters
    ----------
    left, right : ndarray, shape (H, W) or (N, H, W), or EventStream
        Single-channel bins (uint8 kept as is; other numeric dtypes mapped by
        :func:`hybridstereo.representations.normalize_to_uint8`, per frame), or
        streams binned at ``times_us`` (bin end times, µs) over ``window_us``.
    representation : {"count", "binary", "time_surface"}
        How streams become one channel: total event count, any-event mask, or the
        maximum over polarities of a time surface with tau = window_us / 3.

    Returns
    -------
    left8, right8 : ndarray, shape (N, H, W), uint8, C-contiguous
        May share memory with C-contiguous uint8 inputs; the matchers only read them.
    batched : bool
        False when the inputs were single frames ``[H, W]`` (or a scalar ``times_us``).
    """
    check_choice("representation", representation, REPRESENTATIONS)
    out = []
    batched = True
    for name, value in (("left_bins", left), ("right_bins", right)):
        if isinstance(value, EventStream):
            arr = _stream_bins(name, value, times_us, window_us, representation)
            batched = batched and np.ndim(times_us) > 0
        else:
            if times_us is not None or window_us is not None:
                raise ShapeError(f"{name}: times_us/window_us apply to EventStream inputs only, found an array")
            arr = np.asarray(value)
            if arr.ndim not in (2, 3):
                raise ShapeError(f"{name}: expected [H, W] or [N, H, W], found shape {arr.shape}")
            if arr.dtype.kind not in "buif":
                raise ShapeError(f"{name}: expected a numeric array, found dtype {arr.dtype}")
            if arr.dtype.kind == "f" and not np.isfinite(arr).all():
                raise ShapeError(f"{name}: contains NaN or infinite values; bins must be finite")
            batched = batched and arr.ndim == 3
        arr = arr if arr.ndim == 3 else arr[None]
        if arr.shape[0] == 0:
            raise ShapeError(f"{name}: no bins to match (N = 0; empty stack or empty times_us)")
        if arr.shape[1] < 3 or arr.shape[2] < 3:
            raise ShapeError(f"{name}: images must be at least 3x3 pixels, found {arr.shape[1:]}")
        out.append(np.ascontiguousarray(arr) if arr.dtype == np.uint8 else _to_uint8(arr))
    if out[0].shape != out[1].shape:
        raise ShapeError(f"right_bins: shape {out[1].shape} does not match left_bins {out[0].shape}")
    return out[0], out[1], batched
