"""Projector-aware matching: modulation estimate, lock-in demodulation, pattern evidence.

The dot projector is modulated at f_mod (square or sine wave): a dot pixel fires ON
events around each rising edge and OFF events around each falling edge, phase-locked
to the projector, while scene motion and noise fire at phases unrelated to it.

Phase convention: the projector's rising edges (centres of the ON bursts) are at the
times t with ``2π·f_mod·t − phase ≡ 0 (mod 2π)``, t in seconds on the camera's clock.
"""

from __future__ import annotations

import functools

import numba
import numpy as np

from .._errors import EventFormatError
from ..events import EventStream
from . import _kernels as K
from ._inputs import ClassicalError, check_float

TWO_PI = 2.0 * np.pi
_HARMONICS = (1, 3, 5, 7, 9)  # odd harmonics scored by the frequency search


def _check_stream(name: str, stream) -> EventStream:
    if not isinstance(stream, EventStream):
        raise EventFormatError(f"{name}: expected an EventStream, found {type(stream).__name__}")
    return stream


def _signed(stream: EventStream) -> np.ndarray:
    return stream.p.astype(np.float64) * 2.0 - 1.0


def _event_parts(n: int) -> int:
    """Parallel parts for a per-event demodulation kernel: one per Numba thread, each of at least 64 k events."""
    return min(numba.get_num_threads(), n // 65536)


def _phase_of(t_us: np.ndarray, f_hz: float) -> np.ndarray:
    """Modulation phase ``2π·f·t`` (rad, in [0, 2π)) of µs timestamps, exact for large t."""
    period_us = 1e6 / f_hz
    return TWO_PI * (np.mod(t_us.astype(np.float64), period_us) / period_us)


def lock_in(stream: EventStream, f_mod_hz: float) -> complex:
    """Complex lock-in amplitude ``Z = Σ_k s_k·exp(−i·2π·f·t_k)`` (s = +1 ON, −1 OFF).

    For phase-locked dots ``arg Z = −phase``; events at random phases add a random walk.
    """
    f = check_float("f_mod_hz", f_mod_hz, minimum=0.0, open_min=True)
    if len(stream) == 0:
        return 0j
    re, im = K.lock_in_kernel(stream.t, stream.p, 1e6 / f, _event_parts(len(stream)))
    return complex(re, -im)


def estimate_modulation(stream: EventStream, *, f_min_hz: float = 10.0, f_max_hz: float = 20_000.0,
                        f_mod_hz: float | None = None) -> tuple[float, float]:
    """Projector frequency and phase from a camera's event timestamps.

    The periodogram of the polarity-signed event rate (ON − OFF per time bin) peaks at
    f_mod (ON bursts at rising, OFF at falling edges); the peak is refined by
    maximising the exact lock-in amplitude :func:`lock_in` around it.

    Parameters
    ----------
    stream : EventStream
        Events of one camera (the longer, the finer the frequency: resolution ≈ 1/T).
    f_min_hz, f_max_hz : float
        Search band.
    f_mod_hz : float, optional
        Known frequency: only the phase is estimated.

    Returns
    -------
    f_mod_hz : float
    phase : float
        Radians in [0, 2π) (see the module's phase convention).

    Raises
    ------
    EventFormatError
        Fewer than 2 events, or a recording shorter than one period of ``f_min_hz``.
    """
    _check_stream("stream", stream)
    if f_mod_hz is None:
        lo = check_float("f_min_hz", f_min_hz, minimum=0.0, open_min=True)
        hi = check_float("f_max_hz", f_max_hz, minimum=lo, open_min=True)
        if len(stream) < 2:
            raise EventFormatError("stream: needs at least 2 events to estimate the modulation")
        span_us = int(stream.t[-1] - stream.t[0]) + 1
        if span_us * 1e-6 < 1.0 / lo:
            raise EventFormatError(
                f"stream: spans {span_us} µs, shorter than one period of f_min_hz={lo} Hz; "
                "pass a longer recording or f_mod_hz"
            )
        bin_us = max(1, int(1e6 / (4.0 * hi)))
        n_bins = span_us // bin_us + 1
        if n_bins > 1 << 23:  # keep the FFT small: coarser bins lower the highest frequency found
            bin_us = -(-span_us // (1 << 23))
            n_bins = span_us // bin_us + 1
        idx = ((stream.t - stream.t[0]) // bin_us).astype(np.int64)
        rate = np.bincount(idx, weights=_signed(stream), minlength=n_bins)
        n_fft = 1 << int(np.ceil(np.log2(4 * n_bins)))  # ×4 zero padding: finer frequency grid
        power = np.abs(np.fft.rfft(rate, n_fft)) ** 2
        df = 1.0 / (n_fft * bin_us * 1e-6)
        nyquist = 0.5e6 / bin_us
        freqs = np.arange(power.size) * df
        band = np.flatnonzero((freqs >= lo) & (freqs <= min(hi, nyquist)))
        if band.size == 0:
            raise EventFormatError(f"stream: no periodogram frequency inside [{lo}, {hi}] Hz")
        # ON at rising and OFF at falling edges make an alternating pulse train whose odd
        # harmonics are all equally strong: score each candidate by its first odd harmonics
        score = np.zeros(band.size)
        for k in _HARMONICS:
            idx = band * k
            inside = idx < power.size
            score[inside] += power[idx[inside]]
        i = int(band[np.argmax(score)])
        f0 = i * df
        if 0 < i < power.size - 1:
            a, b, c = power[i - 1], power[i], power[i + 1]
            den = a - 2 * b + c
            if den < 0:
                f0 += 0.5 * (a - c) / den * df
        # exact lock-in amplitude on a grid of ±1 periodogram bin, then a parabola through its peak
        grid = f0 + np.linspace(-df, df, 7)
        grid = grid[grid > 0]
        amp = np.array([abs(lock_in(stream, f)) for f in grid])
        j = int(np.argmax(amp))
        f0 = float(grid[j])
        if 0 < j < grid.size - 1:
            den = amp[j - 1] - 2 * amp[j] + amp[j + 1]
            if den < 0:
                f0 += 0.5 * (amp[j - 1] - amp[j + 1]) / den * (grid[1] - grid[0])
    else:
        f0 = check_float("f_mod_hz", f_mod_hz, minimum=0.0, open_min=True)
    z = lock_in(stream, f0)
    phase = float((-np.angle(z)) % TWO_PI) if z != 0 else 0.0
    return f0, phase


def clock_offset_us(left: EventStream, right: EventStream, f_mod_hz: float) -> float:
    """Clock offset of the right camera relative to the left one, from the projector phase.

    Both cameras see the same projector edges, so ``t_right = t_left + offset`` for the
    same physical edge. The answer is known modulo one period: it is wrapped to
    ``(−T/2, T/2]`` with ``T = 1/f_mod``.

    Returns
    -------
    offset_us : float
    """
    _check_stream("left", left)
    _check_stream("right", right)
    f = check_float("f_mod_hz", f_mod_hz, minimum=0.0, open_min=True)
    if len(left) == 0 or len(right) == 0:
        raise EventFormatError("left/right: both streams need events to compare their modulation phase")
    _, phi_l = estimate_modulation(left, f_mod_hz=f)
    _, phi_r = estimate_modulation(right, f_mod_hz=f)
    dphi = (phi_r - phi_l + np.pi) % TWO_PI - np.pi
    if dphi == -np.pi:
        dphi = np.pi
    return float(dphi / (TWO_PI * f) * 1e6)


def _kernel_weights(theta: np.ndarray, sharpness: float) -> np.ndarray:
    """Zero-mean phase kernel ``exp(κ(cos θ − 1)) − e^{−κ}·I0(κ)`` (0 on average over θ)."""
    mean = np.exp(-sharpness) * np.i0(sharpness)
    return np.exp(sharpness * (np.cos(theta) - 1.0)) - mean


def _edge_phase(events: EventStream, f_hz: float, phase: float) -> np.ndarray:
    """Phase (rad) of each event relative to the edge it should belong to: ON ↔ rising (0), OFF ↔ falling (π)."""
    return _phase_of(events.t, f_hz) - phase - np.pi * (1 - events.p.astype(np.float64))


#: Kernel concentrations :func:`choose_sharpness` picks from, and its answer where it cannot tell.
SHARPNESS_GRID = (0.25, 0.5, 1.0, 2.0, 4.0, 8.0, 16.0)
DEFAULT_SHARPNESS = 4.0
_PHASE_BINS = 256
_MIN_SIGMAS = 5.0  # significance a best score needs over events at random phases


@functools.lru_cache(maxsize=64)
def _histogram_kernel(sharpness: float) -> np.ndarray:
    """:func:`_kernel_weights` at the centres of :func:`choose_sharpness`' phase bins (cached per κ, read-only)."""
    g = _kernel_weights((np.arange(_PHASE_BINS) + 0.5) * (TWO_PI / _PHASE_BINS), sharpness)
    g.flags.writeable = False
    return g


def choose_sharpness(events: EventStream, f_mod_hz: float, phase: float, *,
                     candidates=SHARPNESS_GRID, min_score: float = 0.1) -> float:
    """Phase-kernel concentration κ with the best per-event signal-to-noise on ``events``.

    With ``g_κ`` the zero-mean kernel of :func:`pattern_image`, events at unrelated phases add 0
    on average and phase-locked ones ``E[g_κ]``, so ``E[g_κ] / sqrt(E[g_κ²])`` over the events'
    own phase histogram scores how well κ separates dots from the rest: a sharp kernel where the
    dot events are tightly locked among many others (texture, motion: κ = 8–16 measured), a broad
    one where they are spread in phase and little else fires (low light's slow photoreceptor:
    κ = 0.25). Where hardly any event is phase-locked (best score below ``min_score``; measured:
    0.02 on a far outdoor scene whose dots stay under the contrast threshold, 0.5–0.9 where dots are
    seen), or the score is not 5 standard deviations (``5/√N`` for N events at random phases) above
    0 (a few noise events of a dark, static scene), the choice would fit noise, and the default
    κ = 4 is kept: a sharp kernel lets less noise through the evidence test. The pattern images of
    both cameras should use the same κ.

    Parameters
    ----------
    events : EventStream
        Events of one camera, e.g. the history the phase was estimated from.
    f_mod_hz, phase : float
        Projector frequency (Hz) and phase (rad, module convention).
    candidates : sequence of float
        κ values to choose from.
    min_score : float
        Smallest best score that is trusted.

    Returns
    -------
    sharpness : float
        The best candidate; :data:`DEFAULT_SHARPNESS` when ``events`` is empty or the best score is
        below ``min_score`` or under 5 standard deviations of random phases.
    """
    _check_stream("events", events)
    f = check_float("f_mod_hz", f_mod_hz, minimum=0.0, open_min=True)
    grid = [check_float("candidates", k, minimum=0.0, open_min=True) for k in candidates]
    if not grid:
        raise ClassicalError("candidates: expected at least one sharpness")
    floor = check_float("min_score", min_score, minimum=0.0)
    if len(events) == 0:
        return DEFAULT_SHARPNESS
    counts = K.edge_phase_histogram(events.t, events.p, 1e6 / f, check_float("phase", phase, minimum=-1e9),
                                    _PHASE_BINS, _event_parts(len(events)))
    scores = []
    for k in grid:
        g = _histogram_kernel(k)
        scores.append(counts @ g / np.sqrt(counts.sum() * (counts @ (g * g))))
    best = int(np.argmax(scores))
    # for events at random phases a score is ~N(0, 1/N): ask for 5 sigma as well as the floor
    trusted = scores[best] >= floor and scores[best] * np.sqrt(len(events)) >= _MIN_SIGMAS
    return float(grid[best]) if trusted else DEFAULT_SHARPNESS


def _check_sharpness(sharpness):
    if isinstance(sharpness, str):
        if sharpness != "auto":
            raise ClassicalError(f"sharpness: expected a positive number or 'auto', found {sharpness!r}")
        return sharpness
    return check_float("sharpness", sharpness, minimum=0.0, open_min=True)


def pattern_image(stream: EventStream, t_end_us: int, window_us: int, f_mod=None, *, phase: float | None = None,
                  sharpness: float | str = "auto", history_us: int | None = None) -> np.ndarray:
    """Lock-in demodulated image of the projector's dots over ``[t_end_us − window_us, t_end_us)``.

    Each event gets the weight ``g(θ)`` of a zero-mean phase kernel, with θ its phase
    relative to the edge it should belong to (rising edge for ON, falling edge for OFF):
    phase-locked dot events add up, events at unrelated phases (scene motion, noise)
    average to zero. The image is normalised so that a pixel firing one event at every
    projector edge of the window scores 1; negative sums are clipped to 0.

    Parameters
    ----------
    stream : EventStream
    t_end_us, window_us : int
        Window end (exclusive) and length in µs.
    f_mod : float, optional
        Projector frequency (Hz); estimated with :func:`estimate_modulation` from the
        events of ``history_us`` before ``t_end_us`` when None.
    phase : float, optional
        Projector phase (rad, module convention); estimated from the same history when None.
    sharpness : float or "auto"
        Kernel concentration κ: the kernel's half width is about ``1/(2π·f·√κ)`` s. ``"auto"``:
        :func:`choose_sharpness` on the history's events.
    history_us : int, optional
        Events used to estimate f_mod/phase/sharpness: default max(window_us, 0.5 s), ending at t_end_us.

    Returns
    -------
    image : ndarray, shape (H, W), float32, ≥ 0
        All zeros when the history holds fewer than 2 events.

    Raises
    ------
    EventFormatError
        ``f_mod`` is None and the history is too short to estimate it (see
        :func:`estimate_modulation`).
    """
    _check_stream("stream", stream)
    if isinstance(window_us, bool) or not isinstance(window_us, (int, np.integer)) or window_us <= 0:
        raise ClassicalError(f"window_us: expected a positive integer, found {window_us!r}")
    k = _check_sharpness(sharpness)
    t_end_us = int(t_end_us)
    past = None
    if f_mod is None or phase is None or k == "auto":
        hist = max(int(window_us), 500_000) if history_us is None else int(history_us)
        past = stream.window(t_end_us - hist, t_end_us)
        if len(past) < 2:
            return np.zeros(stream.shape, np.float32)
    if f_mod is None or phase is None:
        if f_mod is None:
            f_mod, phase_est = estimate_modulation(past)
        else:
            f_mod, phase_est = estimate_modulation(past, f_mod_hz=f_mod)
        phase = phase_est if phase is None else phase
    f = check_float("f_mod", f_mod, minimum=0.0, open_min=True)
    phase = check_float("phase", phase, minimum=-1e9)
    if k == "auto":
        k = choose_sharpness(past, f, phase)
    win = stream.window(t_end_us - int(window_us), t_end_us)
    image = np.zeros(stream.shape, np.float64)
    if len(win):
        weights = _kernel_weights(_edge_phase(win, f, phase), k)
        flat = win.y.astype(np.int64) * stream.width + win.x.astype(np.int64)
        image = np.bincount(flat, weights=weights, minlength=stream.height * stream.width).reshape(stream.shape)
    n_edges = 2.0 * f * window_us * 1e-6
    scale = n_edges * float(_kernel_weights(np.zeros(1), k)[0])
    return np.clip(image / scale, 0.0, None).astype(np.float32)


def pattern_evidence(pattern, *, window: tuple[int, int] = (7, 9)) -> np.ndarray:
    """Local pattern evidence: mean of a pattern image over a ``(win_h, win_w)`` box.

    Parameters
    ----------
    pattern : ndarray, shape (H, W) or (N, H, W)
        Output of :func:`pattern_image`.
    window : (int, int)
        Box height and width (the census window by default).

    Returns
    -------
    evidence : ndarray, same shape, float32 (0 where no dot is near)
    """
    import cv2

    arr = np.asarray(pattern, dtype=np.float32)
    frames = arr.reshape((-1,) + arr.shape[-2:])
    out = np.stack([cv2.blur(f, (int(window[1]), int(window[0])), borderType=cv2.BORDER_REPLICATE) for f in frames])
    return out.reshape(arr.shape)


def _first_frequency(stream: EventStream, times: np.ndarray, hist_us: int, f_min_hz: float = 10.0):
    """f_mod from the history before the first bin end that has one period of ``f_min_hz``.

    Causal for that bin and all later ones; earlier bins (too little history) use it too.
    Returns None when no bin has enough history.
    """
    for t in times:
        past = stream.window(int(t) - hist_us, int(t))
        if len(past) >= 2 and (int(past.t[-1]) - int(past.t[0])) * 1e-6 >= 1.0 / f_min_hz:
            return estimate_modulation(past, f_min_hz=f_min_hz)[0]
    return None


def pattern_sgm(left: EventStream, right: EventStream, times_us, window_us: int, *, f_mod=None,
                sharpness: float | str = "auto", min_evidence: float = 0.01, clock_sync: bool = True,
                return_confidence: bool = False, **census_kwargs):
    """Census SGM on lock-in pattern images, answering only where the dots are seen.

    Parameters
    ----------
    left, right : EventStream
    times_us : int or array_like of int
        Bin end times (µs).
    window_us : int
        Bin length (µs).
    f_mod : float, optional
        Projector frequency; when None it is estimated once from the left events of the
        0.5 s before the first bin end with at least 0.1 s of history (bins before it,
        if any, reuse that estimate). Each bin's phases come from the 0.5 s before its
        end (causal).
    sharpness : float or "auto"
        Phase kernel concentration (see :func:`pattern_image`); ``"auto"``: per bin,
        :func:`choose_sharpness` on the left camera's history, used for both cameras.
    min_evidence : float
        Pixels whose local evidence (:func:`pattern_evidence` of the left pattern image)
        is below this get NaN: no dots in the window → no answer rather than a guess.
    clock_sync : bool
        Estimate each camera's own projector phase (True), so a left-right clock
        offset does not blur either pattern; False uses the left phase for both.
    return_confidence : bool
        Also return ``census margin × min(1, evidence / (4·min_evidence))``.
    **census_kwargs
        Passed to :func:`hybridstereo.census_sgm` (``max_disp``, ``window``, …).

    Returns
    -------
    disparity : ndarray, shape (H, W) or (N, H, W), float32
        NaN where there is no answer (plus confidence with ``return_confidence``).
    """
    from ._census import WINDOWS, census_sgm

    _check_stream("left", left)
    _check_stream("right", right)
    times = np.atleast_1d(np.asarray(times_us, dtype=np.int64))
    m_ev = check_float("min_evidence", min_evidence, minimum=0.0)
    sharpness = _check_sharpness(sharpness)
    hist = max(int(window_us), 500_000)
    if f_mod is None:
        f_mod = _first_frequency(left, times, hist)
    pats_l, pats_r = [], []
    for t in times:
        past_l = left.window(int(t) - hist, int(t))
        past_r = right.window(int(t) - hist, int(t))
        if f_mod is None or len(past_l) < 2 or len(past_r) < 2:
            pats_l.append(np.zeros(left.shape, np.float32))
            pats_r.append(np.zeros(right.shape, np.float32))
            continue
        phi_l = estimate_modulation(past_l, f_mod_hz=f_mod)[1]
        phi_r = estimate_modulation(past_r, f_mod_hz=f_mod)[1] if clock_sync else phi_l
        kappa = choose_sharpness(past_l, f_mod, phi_l) if sharpness == "auto" else sharpness
        pats_l.append(pattern_image(left, int(t), window_us, f_mod, phase=phi_l, sharpness=kappa))
        pats_r.append(pattern_image(right, int(t), window_us, f_mod, phase=phi_r, sharpness=kappa))
    pl, pr = np.stack(pats_l), np.stack(pats_r)
    win = WINDOWS[census_kwargs.get("window", "9x7")]
    evidence = pattern_evidence(pl, window=win)
    disp, conf = census_sgm(pl[:, None], pr[:, None], return_confidence=True, **census_kwargs)  # [N, 1, H, W]
    weak = evidence < m_ev
    disp[weak] = np.nan
    conf = np.where(weak, 0.0, conf * np.minimum(1.0, evidence / max(4.0 * m_ev, 1e-12))).astype(np.float32)
    if np.ndim(times_us) == 0:
        disp, conf = disp[0], conf[0]
    return (disp, conf) if return_confidence else disp
