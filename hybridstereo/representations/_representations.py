"""Event representations: images, voxel grids, surfaces and stacks (DESIGN §2, §6).

Every function takes an :class:`~hybridstereo.events.EventStream` and returns a
new array (inputs are never modified). Called with the stream alone, the whole
stream is one window ``[t_first, t_last + 1)`` µs and the output is ``[C, H, W]``.
Called with ``times_us=`` and ``window_us=``, bin k holds the events with
``times_us[k] - window_us <= t < times_us[k]`` (half-open, bins *ending* at the
label times, DESIGN §2), the output is ``[N, C, H, W]`` for a 1-D ``times_us`` and
``[C, H, W]`` for a scalar one (a scalar never adds an axis), and all bins go through
one Numba kernel call (plus one per-pixel finishing kernel for the paper image
and the surfaces) — never a Python loop over bins. An empty stream or bin gives zeros (the surface of active
events gives its documented fill value, NaN).
"""

from __future__ import annotations

import numba
import numpy as np

from . import _kernels as K
from ._bins import (
    RepresentationError,
    check_int,
    check_positive_float,
    check_stream,
    finish,
    plan,
    resolve_bins,
)

#: ImageNet channel means (R, G, B) used by :func:`paper_image`.
IMAGENET_MEAN = (0.485, 0.456, 0.406)
#: ImageNet channel standard deviations (R, G, B) used by :func:`paper_image`.
IMAGENET_STD = (0.229, 0.224, 0.225)

_MAX_STACKS = 32


def _shape(stream, bins, channels):
    return (bins.bounds.shape[0], channels, stream.height, stream.width)


def _n_events(bins):
    return int((bins.bounds[:, 1] - bins.bounds[:, 0]).sum())


def count_image(stream, *, times_us=None, window_us=None) -> np.ndarray:
    """Per-pixel event counts, one channel per polarity.

    Parameters
    ----------
    stream : EventStream
    times_us : int or array_like of int, shape (N,), optional
        Bin end times (µs); needs ``window_us``. A scalar gives one bin without the N axis.
    window_us : int, optional
        Bin length (µs).

    Returns
    -------
    counts : ndarray, shape (2, H, W) or (N, 2, H, W), float32
        ``(N, 2, H, W)`` only for a 1-D ``times_us``.
        Channel 0 = OFF, 1 = ON; exact integers (float32 holds counts up to 2**24).
    """
    check_stream(stream)
    bins = resolve_bins(stream, times_us, window_us)
    out = np.zeros(_shape(stream, bins, 2), dtype=np.float32)
    how = plan(len(bins.bounds), _n_events(bins))
    if how == 0:
        K.count_serial(stream.events, bins.bounds, out)
    else:
        K.count_parallel(stream.events, bins.bounds, how, out)
    return finish(out, bins)


def _marks(stream, bins):
    out = np.zeros(_shape(stream, bins, 2), dtype=np.uint8)
    how = plan(len(bins.bounds), _n_events(bins))
    if how == 0:
        K.mark_serial(stream.events, bins.bounds, out)
    else:
        K.mark_parallel(stream.events, bins.bounds, how, out)
    return out


def binary_image(stream, *, times_us=None, window_us=None) -> np.ndarray:
    """1 where a pixel had at least one event of that polarity, else 0.

    Parameters are those of :func:`count_image`.

    Returns
    -------
    image : ndarray, shape (2, H, W) or (N, 2, H, W), float32
        Channel 0 = OFF, 1 = ON; values in {0, 1}.
    """
    check_stream(stream)
    bins = resolve_bins(stream, times_us, window_us)
    return finish(_marks(stream, bins).astype(np.float32), bins)


def paper_image(stream, *, times_us=None, window_us=None, normalize=True) -> np.ndarray:
    """The 3-channel event image that ActiveEventNet takes as input (DESIGN §6).

    An RGB image with a white background; pixels with an ON event are red
    (255, 0, 0), pixels with an OFF event blue (0, 0, 255) — OFF overwrites ON,
    whatever the order of the events. The image is divided by 255 and, with
    ``normalize=True``, ImageNet-normalised per channel:
    ``(value - IMAGENET_MEAN[c]) / IMAGENET_STD[c]``.

    Parameters
    ----------
    stream, times_us, window_us
        As in :func:`count_image`.
    normalize : bool
        Apply the ImageNet normalisation (the network's input); ``False`` gives
        values in [0, 1] for display.

    Returns
    -------
    image : ndarray, shape (3, H, W) or (N, 3, H, W), float32
        Channels R, G, B. An empty bin is all white (1.0 before normalisation).
    """
    check_stream(stream)
    if not isinstance(normalize, (bool, np.bool_)):
        raise RepresentationError(f"normalize: expected a bool, found {normalize!r}")
    bins = resolve_bins(stream, times_us, window_us)
    colours = np.array([[255.0, 255.0, 255.0], [255.0, 0.0, 0.0], [0.0, 0.0, 255.0]]) / 255.0
    if normalize:
        colours = (colours - np.asarray(IMAGENET_MEAN)) / np.asarray(IMAGENET_STD)
    out = np.empty(_shape(stream, bins, 3), dtype=np.float32)
    K.paper_from_marks(_marks(stream, bins), colours.astype(np.float32), out)
    return finish(out, bins)


def voxel_grid(stream, *, num_bins=5, times_us=None, window_us=None, signed=True) -> np.ndarray:
    """Event volume with bilinear interpolation in time (Zhu et al. 2019 style).

    For a window ``[start, start + window)`` each event gets the normalised time
    ``τ = (num_bins - 1) · (t - start) / window`` ∈ [0, num_bins - 1) and adds
    ``v · (1 - frac(τ))`` to bin ``floor(τ)`` and ``v · frac(τ)`` to bin
    ``floor(τ) + 1``, with ``v = +1`` for ON and ``-1`` for OFF (``signed=True``)
    or ``+1`` for both. No further normalisation is applied: summing over the
    time bins gives, per pixel, ON − OFF counts (or the total count). Unlike
    peers that normalise by the first and last event, the time axis is the
    window itself, so bins of different label times are comparable.

    Parameters
    ----------
    stream, times_us, window_us
        As in :func:`count_image`.
    num_bins : int
        Number of time bins B (≥ 1).
    signed : bool
        Polarity as ±1 (True) or count both polarities as +1 (False).

    Returns
    -------
    voxels : ndarray, shape (B, H, W) or (N, B, H, W), float32
        Accumulated in float64, stored as float32.
    """
    check_stream(stream)
    num_bins = check_int("num_bins", num_bins, minimum=1, maximum=1024)
    if not isinstance(signed, (bool, np.bool_)):
        raise RepresentationError(f"signed: expected a bool, found {signed!r}")
    bins = resolve_bins(stream, times_us, window_us)
    out = np.zeros(_shape(stream, bins, num_bins), dtype=np.float32)
    args = (stream.events, bins.bounds, bins.starts_us, bins.windows_us, bool(signed))
    how = plan(len(bins.bounds), _n_events(bins))
    if how == 0:
        K.voxel_serial(*args, out)
    else:
        K.voxel_parallel(*args, how, out)
    return finish(out, bins)


def _last_times(stream, bins):
    out = np.full(_shape(stream, bins, 2), K.NO_TIME, dtype=np.int64)
    how = plan(len(bins.bounds), _n_events(bins))
    if how == 0:
        K.last_time_serial(stream.events, bins.bounds, out)
    else:
        K.last_time_parallel(stream.events, bins.bounds, how, out)
    return out


def surface_of_active_events(stream, *, times_us=None, window_us=None) -> np.ndarray:
    """Timestamp of the latest event per polarity and pixel (SAE).

    Parameters are those of :func:`count_image`.

    Returns
    -------
    sae : ndarray, shape (2, H, W) or (N, 2, H, W), float64
        Latest timestamp in µs (exact for |t| < 2**53 µs); **NaN where the pixel
        had no event of that polarity** in the window. Channel 0 = OFF, 1 = ON.
    """
    check_stream(stream)
    bins = resolve_bins(stream, times_us, window_us)
    last = _last_times(stream, bins)
    out = np.empty(last.shape, dtype=np.float64)
    K.sae_from_last_time(last, out)
    return finish(out, bins)


def time_surface(stream, *, tau_us, t_ref_us=None, times_us=None, window_us=None) -> np.ndarray:
    """Exponentially decaying time surface per polarity.

    ``S[p, y, x] = exp(-(t_ref - t_last[p, y, x]) / tau_us)`` with ``t_last`` the
    latest event of polarity p at (y, x) in the window, and 0 where there is none.
    Only events inside the window count (a batched call does not carry memory
    from one bin into the next).

    Parameters
    ----------
    stream, times_us, window_us
        As in :func:`count_image`.
    tau_us : float
        Decay time constant in µs (> 0).
    t_ref_us : int, optional
        Reference time in µs (unbatched calls only); defaults to the window end,
        i.e. ``t_last + 1`` of the stream, or ``times_us[k]`` for bin k. Must not
        be before the stream's last event.

    Returns
    -------
    surface : ndarray, shape (2, H, W) or (N, 2, H, W), float32
        Values in (0, 1]; channel 0 = OFF, 1 = ON.
    """
    check_stream(stream)
    tau = check_positive_float("tau_us", tau_us)
    bins = resolve_bins(stream, times_us, window_us)
    t_ref = bins.ends_us
    if t_ref_us is not None:
        if times_us is not None:
            raise RepresentationError("t_ref_us: not allowed with times_us (each bin decays to its own end time)")
        ref = check_int("t_ref_us", t_ref_us, minimum=-(2**62))
        if len(stream) and ref < int(stream.t[-1]):
            raise RepresentationError(
                f"t_ref_us: {ref} µs is before the stream's last event ({int(stream.t[-1])} µs); "
                "window the stream first (stream.window(start_us, t_ref_us))"
            )
        t_ref = np.array([ref], dtype=np.int64)
    last = _last_times(stream, bins)
    out = np.empty(last.shape, dtype=np.float32)
    K.decay_from_last_time(last, t_ref, tau, out)
    return finish(out, bins)


def event_stack(stream, *, num_stacks=10, num_events=None, times_us=None, window_us=None) -> np.ndarray:
    """Mixed-density event stack (SE-CFF, Nam et al., CVPR 2022).

    Of the n events of a window, stack k (k = 0 … S-1) uses the newest
    ``ceil(n / 2**k)`` events, and holds per pixel the polarity (+1 ON, -1 OFF)
    of the newest of them at that pixel, 0 where none. Stack 0 is the densest
    (all n events), stack S-1 the sparsest and most recent. The counts equal
    SE-CFF's halving (n, n/2, n/4, …) whenever n is divisible by 2**(S-1);
    SE-CFF's code rounds the odd cases differently. Only the past stacks are
    built (SE-CFF's "future" half needs events after the label time).

    Parameters
    ----------
    stream, times_us, window_us
        As in :func:`count_image`; with ``num_events`` given, ``window_us`` may be
        left out to take the events before each ``times_us[k]`` regardless of age.
    num_stacks : int
        Number of stacks S (1 … 32).
    num_events : int, optional
        Use only the newest ``num_events`` events of each window (SE-CFF fixes
        the event count per sample).

    Returns
    -------
    stack : ndarray, shape (S, H, W) or (N, S, H, W), float32
        Values in {-1, 0, +1}.
    """
    check_stream(stream)
    num_stacks = check_int("num_stacks", num_stacks, minimum=1, maximum=_MAX_STACKS)
    if num_events is not None:
        num_events = check_int("num_events", num_events, minimum=1)
    if times_us is not None and window_us is None and num_events is not None:
        ends = resolve_bins(stream, times_us, 1).ends_us
        i1 = stream.index_at(ends)
        bounds = np.stack([np.maximum(i1 - num_events, 0), i1], axis=1).astype(np.int64)
        batched = np.ndim(times_us) > 0
    else:
        bins = resolve_bins(stream, times_us, window_us)
        bounds = bins.bounds.copy()
        if num_events is not None:
            bounds[:, 0] = np.maximum(bounds[:, 0], bounds[:, 1] - num_events)
        batched = bins.batched
    out = np.zeros((bounds.shape[0], num_stacks, stream.height, stream.width), dtype=np.float32)
    bounds = np.ascontiguousarray(bounds)
    if numba.get_num_threads() <= 1 or bounds.shape[0] <= 1:  # a bin is one pass: no chunking
        K.event_stack_serial(stream.events, bounds, out)
    else:
        K.event_stack_parallel(stream.events, bounds, out)
    return out if batched else out[0]
