"""Reduce representations to one channel and map them to 8-bit images."""

from __future__ import annotations

import numpy as np

from .._errors import ShapeError
from ._bins import RepresentationError

_MODES = ("sum", "abs_sum", "on_minus_off", "max", "mean")


def to_single_channel(rep, *, mode="sum") -> np.ndarray:
    """Reduce a multi-channel representation to one channel (e.g. for a matcher).

    Parameters
    ----------
    rep : array_like, shape (C, H, W) or (N, C, H, W)
        Any representation of this package (the channel axis is the one before H, W).
    mode : {"sum", "abs_sum", "on_minus_off", "max", "mean"}
        ``"sum"``: sum over channels (count image → total count; voxel grid →
        ON − OFF when signed). ``"abs_sum"``: sum of absolute values (a signed
        voxel grid's activity, which ``"sum"`` cancels). ``"on_minus_off"``:
        channel 1 − channel 0 of a polarity-pair representation (needs C = 2).
        ``"max"``: channel maximum (a binary image → any event). ``"mean"``: mean.

    Returns
    -------
    image : ndarray, shape (1, H, W) or (N, 1, H, W), float32
        The channel axis is kept (C = 1), so the result is what the matchers take and a
        stack of bins stays distinct from a multi-channel image.
    """
    arr = np.asarray(rep)
    if arr.ndim not in (3, 4):
        raise ShapeError(f"rep: expected [C, H, W] or [N, C, H, W], found shape {arr.shape}")
    if mode not in _MODES:
        raise RepresentationError(f"mode: expected one of {_MODES}, found {mode!r}")
    if arr.dtype.kind not in "biuf":
        raise ShapeError(f"rep: expected a numeric array, found dtype {arr.dtype}")
    axis = arr.ndim - 3
    a = arr.astype(np.float64, copy=False)
    if mode == "sum":
        out = a.sum(axis=axis, keepdims=True)
    elif mode == "abs_sum":
        out = np.abs(a).sum(axis=axis, keepdims=True)
    elif mode == "on_minus_off":
        if arr.shape[axis] != 2:
            raise ShapeError(f"rep: mode 'on_minus_off' needs 2 channels (OFF, ON), found {arr.shape[axis]}")
        out = np.take(a, [1], axis=axis) - np.take(a, [0], axis=axis)
    elif mode == "max":
        out = a.max(axis=axis, keepdims=True)
    else:
        out = a.mean(axis=axis, keepdims=True)
    return out.astype(np.float32)


def normalize_to_uint8(img, *, clip_percentile=99.0) -> np.ndarray:
    """Map a single-channel image (or a batch) to uint8 for display or 8-bit matchers.

    The scale ``s`` is the ``clip_percentile``-th percentile of ``|img|`` over the
    non-zero finite pixels of each frame (sparse event images are not washed out
    by the many empty pixels); values beyond ``s`` are clipped.

    * Non-negative frames: ``[0, s] → [0, 255]``.
    * Frames with negative values: ``[-s, s] → [0, 255]``, zero at 128 (rounded 127.5).

    NaN maps to 0; an all-zero frame maps to 0 everywhere.

    Parameters
    ----------
    img : array_like, shape (H, W), (1, H, W), (N, 1, H, W) or any (..., H, W)
        Every trailing ``[H, W]`` frame is scaled on its own.
    clip_percentile : float
        In (0, 100]; 100 scales by the maximum.

    Returns
    -------
    image : ndarray, same shape, uint8
    """
    arr = np.asarray(img)
    if arr.ndim < 2:
        raise ShapeError(f"img: expected [H, W] frames (e.g. [1, H, W] or [N, 1, H, W]), found shape {arr.shape}")
    if arr.dtype.kind not in "biuf":
        raise ShapeError(f"img: expected a numeric array, found dtype {arr.dtype}")
    if isinstance(clip_percentile, bool) or not isinstance(clip_percentile, (int, float, np.integer, np.floating)) \
            or not 0 < float(clip_percentile) <= 100:
        raise RepresentationError(f"clip_percentile: expected a number in (0, 100], found {clip_percentile!r}")
    frames = arr.reshape((-1,) + arr.shape[-2:]).astype(np.float64)
    out = np.zeros(frames.shape, dtype=np.uint8)
    for i, f in enumerate(frames):
        finite = np.isfinite(f)
        mags = np.abs(f[finite & (f != 0)])
        if mags.size == 0:
            continue
        s = np.percentile(mags, clip_percentile)
        g = np.where(finite, f, 0.0)
        if (g < 0).any():
            scaled = (np.clip(g / s, -1.0, 1.0) + 1.0) * 127.5
        else:
            scaled = np.clip(g / s, 0.0, 1.0) * 255.0
        out[i] = np.where(finite, np.rint(scaled), 0).astype(np.uint8)
    return out.reshape(arr.shape)
