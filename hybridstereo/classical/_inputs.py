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


#: The layouts a matcher takes, in the package's one rule: the axis before (H, W) is channels.
LAYOUTS = "[H, W], [1, H, W] (one single-channel image) or [N, 1, H, W] (a batch)"


def _layout_error(name: str, shape: tuple) -> ShapeError:
    """Why ``shape`` is not a single-channel image or batch, and how to make one."""
    channels = shape[-3]
    if shape[-1] in (1, 3, 4) and channels > 4:
        return ShapeError(
            f"{name}: shape {shape} looks like a channels-last [H, W, C] image (C = {shape[-1]}); matchers take "
            f"{LAYOUTS}: convert it to grey first (e.g. cv2.cvtColor(img, cv2.COLOR_RGB2GRAY))"
        )
    kind = "[C, H, W] image" if len(shape) == 3 else "[N, C, H, W] batch"
    return ShapeError(
        f"{name}: shape {shape} is a {kind} with C = {channels} channels; matchers take {LAYOUTS}: reduce the "
        "channels with hybridstereo.representations.to_single_channel, or pass a stack of N frames as stack[:, None]"
    )


def single_channel_frames(name: str, value) -> tuple[np.ndarray, bool]:
    """``value`` as ``[N, H, W]`` frames plus whether it was a batch (``[N, 1, H, W]``).

    Raises :class:`ShapeError` for anything but :data:`LAYOUTS` with a numeric, finite dtype.
    """
    arr = np.asarray(value)
    if arr.ndim not in (2, 3, 4):
        raise ShapeError(f"{name}: expected {LAYOUTS}, found shape {arr.shape}")
    if arr.ndim >= 3 and arr.shape[-3] != 1:
        raise _layout_error(name, arr.shape)
    if arr.dtype.kind not in "buif":
        raise ShapeError(f"{name}: expected a numeric array, found dtype {arr.dtype}")
    if arr.dtype.kind == "f" and not np.isfinite(arr).all():
        raise ShapeError(f"{name}: contains NaN or infinite values; bins must be finite")
    frames = arr.reshape((-1,) + arr.shape[-2:])
    return frames, arr.ndim == 4


def _uint8_frames(name: str, frames: np.ndarray) -> np.ndarray:
    if frames.shape[0] == 0:
        raise ShapeError(f"{name}: no bins to match (N = 0; empty stack or empty times_us)")
    if frames.shape[1] < 3 or frames.shape[2] < 3:
        raise ShapeError(f"{name}: images must be at least 3x3 pixels, found {frames.shape[1:]}")
    return np.ascontiguousarray(frames) if frames.dtype == np.uint8 else _to_uint8(frames)


def pair_as_uint8(left, right) -> tuple[np.ndarray, np.ndarray]:
    """One rectified pair (``[H, W]`` or ``[1, H, W]``, any numeric dtype) as two uint8 ``[H, W]`` images."""
    out = []
    for name, value in (("left", left), ("right", right)):
        frames, batched = single_channel_frames(name, value)
        if batched:
            raise ShapeError(f"{name}: compute() matches one pair ([H, W] or [1, H, W]), found a batch "
                             f"{np.shape(value)}; use the function form (sgm, census_sgm) for batches")
        out.append(_uint8_frames(name, frames)[0])
    if out[0].shape != out[1].shape:
        raise ShapeError(f"right: shape {out[1].shape} does not match left {out[0].shape}")
    return out[0], out[1]


def bins_as_uint8(left, right, *, times_us=None, window_us=None, representation="count"):
    """Matching pairs of uint8 bins from arrays or event streams.

    Parameters
    ----------
    left, right : ndarray, shape (H, W), (1, H, W) or (N, 1, H, W), or EventStream
        Single-channel bins in the package's one layout rule (the axis before H, W is
        channels: a 2-channel count image or an [H, W, 3] picture raises
        :class:`ShapeError`), uint8 kept as is, other numeric dtypes mapped by
        :func:`hybridstereo.representations.normalize_to_uint8`, per frame; or streams
        binned at ``times_us`` (bin end times, µs) over ``window_us``.
    representation : {"count", "binary", "time_surface"}
        How streams become one channel: total event count, any-event mask, or the
        maximum over polarities of a time surface with tau = window_us / 3.

    Returns
    -------
    left8, right8 : ndarray, shape (N, H, W), uint8, C-contiguous
        May share memory with C-contiguous uint8 inputs; the matchers only read them.
    batched : bool
        True for ``[N, 1, H, W]`` inputs and 1-D ``times_us``; False for one image
        (``[H, W]``, ``[1, H, W]`` or a scalar ``times_us``): the output then has no N axis.
    """
    check_choice("representation", representation, REPRESENTATIONS)
    out = []
    batched = True
    for name, value in (("left_bins", left), ("right_bins", right)):
        if isinstance(value, EventStream):
            frames, _ = single_channel_frames(name, _stream_bins(name, value, times_us, window_us, representation))
            batched = batched and np.ndim(times_us) > 0
        else:
            if times_us is not None or window_us is not None:
                raise ShapeError(f"{name}: times_us/window_us apply to EventStream inputs only, found an array")
            frames, is_batch = single_channel_frames(name, value)
            batched = batched and is_batch
        out.append(_uint8_frames(name, frames))
    if out[0].shape != out[1].shape:
        raise ShapeError(f"right_bins: shape {out[1].shape} does not match left_bins {out[0].shape}")
    return out[0], out[1], batched
