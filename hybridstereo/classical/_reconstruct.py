"""Model-based intensity reconstruction from events (a weight-free stand-in for E2VID).

Per-pixel leaky (high-pass) integration of events and its complementary-filter form
with APS frames, after C. Scheerlinck, N. Barnes, R. Mahony, "Continuous-time
intensity estimation using event cameras", ACCV 2018. With the log frame L_F (0 when
there are no frames) and cut-off α (rad/s):

    dL̂/dt = E(t) − α (L̂ − L_F)

so between events L̂ relaxes towards L_F, and each event adds ±c (the contrast step).
The state is exact in continuous time and readable at any instant.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._errors import EventFormatError, ShapeError
from ..events import EventStream
from . import _kernels as K
from ._inputs import ClassicalError, check_choice, check_float


@dataclass(frozen=True)
class ReconstructionSettings:
    """Settings of the complementary filter.

    Attributes
    ----------
    cutoff_hz : float
        Cut-off frequency f_c of the high-pass (α = 2π f_c rad/s): events older than
        about 1/α fade. Larger → less drift and smear, shorter memory.
    contrast_on, contrast_off : float
        Log-intensity step of one ON / OFF event (the sensor's contrast thresholds).
    frame_eps : float
        Added to APS frame values before the log (frames in [0, 255] or [0, 1]).
    """

    cutoff_hz: float = 5.0
    contrast_on: float = 0.2
    contrast_off: float = 0.2
    frame_eps: float = 1.0

    def __post_init__(self):
        check_float("cutoff_hz", self.cutoff_hz, minimum=0.0)
        check_float("contrast_on", self.contrast_on, minimum=0.0, open_min=True)
        check_float("contrast_off", self.contrast_off, minimum=0.0, open_min=True)
        check_float("frame_eps", self.frame_eps, minimum=0.0, open_min=True)

    @property
    def alpha_per_us(self) -> float:
        """α in 1/µs."""
        return 2.0 * np.pi * self.cutoff_hz * 1e-6


class IntensityReconstructor:
    """Streaming complementary filter: ``push(events)``, ``push_frame(frame, t_us)``, ``image(t_us)``.

    Parameters
    ----------
    height, width : int
        Sensor size in pixels.
    settings : ReconstructionSettings, optional
    t0_us : int
        Time of the initial (all-zero log) state.

    Notes
    -----
    Events must arrive in time order and not before the last pushed event or frame
    (causal filter). Each event costs O(1); reading an image costs O(H·W).
    """

    def __init__(self, height: int, width: int, *, settings: ReconstructionSettings | None = None, t0_us: int = 0):
        if settings is None:
            settings = ReconstructionSettings()
        if not isinstance(settings, ReconstructionSettings):
            raise ClassicalError(f"settings: expected ReconstructionSettings, found {type(settings).__name__}")
        for name, v in (("height", height), ("width", width)):
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
                raise ClassicalError(f"{name}: expected a positive integer, found {v!r}")
        self.settings = settings
        self.shape = (int(height), int(width))
        self._log = np.zeros(self.shape, np.float64)
        self._t = np.full(self.shape, int(t0_us), np.int64)
        self._log_frame = np.zeros(self.shape, np.float64)
        self._now_us = int(t0_us)
        self._has_frame = False

    @property
    def t_us(self) -> int:
        """Time of the latest event or frame pushed (µs)."""
        return self._now_us

    def push(self, events: EventStream) -> "IntensityReconstructor":
        """Integrate a time-sorted chunk of events (all at or after :attr:`t_us`)."""
        if not isinstance(events, EventStream):
            raise EventFormatError(f"events: expected an EventStream, found {type(events).__name__}")
        if events.shape != self.shape:
            raise EventFormatError(f"events: sensor {events.shape} (H, W) does not match the reconstructor's {self.shape}")
        if len(events) == 0:
            return self
        if int(events.t[0]) < self._now_us:
            raise EventFormatError(
                f"events: first timestamp {int(events.t[0])} µs is before the filter time {self._now_us} µs; "
                "push chunks in time order"
            )
        s = self.settings
        K.leaky_integrate_kernel(events.x, events.y, events.t, events.p, self._log, self._t, self._log_frame,
                                 s.alpha_per_us, s.contrast_on, s.contrast_off)
        self._now_us = int(events.t[-1])
        return self

    def _decay_to(self, t_us: int) -> np.ndarray:
        dt = (t_us - self._t).astype(np.float64)
        return self._log_frame + (self._log - self._log_frame) * np.exp(-self.settings.alpha_per_us * dt)

    def push_frame(self, frame, t_us: int) -> "IntensityReconstructor":
        """Use an APS frame taken at ``t_us`` as the new low-frequency reference L_F.

        The first frame also initialises the state (L̂ ← L̂ + L_F); later ones only
        change the reference that L̂ relaxes to with rate α (the complementary filter).

        Parameters
        ----------
        frame : ndarray, shape (H, W)
            Linear intensity (not log), ≥ 0.
        t_us : int
            Exposure time stamp, not before :attr:`t_us`.
        """
        arr = np.asarray(frame)
        if arr.shape != self.shape or arr.dtype.kind not in "uif":
            raise ShapeError(f"frame: expected a numeric array of shape {self.shape}, found {arr.dtype} {arr.shape}")
        if arr.dtype.kind == "f" and (not np.isfinite(arr).all() or (arr < 0).any()):
            raise ShapeError("frame: values must be finite and >= 0")
        t_us = int(t_us)
        if t_us < self._now_us:
            raise EventFormatError(f"t_us: frame time {t_us} µs is before the filter time {self._now_us} µs")
        log_frame = np.log(arr.astype(np.float64) + self.settings.frame_eps)
        # the first frame initialises the state (events so far are offsets on top of it);
        # later frames only move the reference the state relaxes to
        self._log = self._decay_to(t_us) + (log_frame if not self._has_frame else 0.0)
        self._t[:] = t_us
        self._log_frame = log_frame
        self._has_frame = True
        self._now_us = t_us
        return self

    def log_image(self, t_us: int) -> np.ndarray:
        """Log intensity L̂ at ``t_us`` (≥ the last pushed time), float32 ``[H, W]``."""
        t_us = int(t_us)
        if t_us < self._now_us:
            raise EventFormatError(f"t_us: {t_us} µs is before the last pushed event or frame ({self._now_us} µs)")
        return self._decay_to(t_us).astype(np.float32)

    def image(self, t_us: int) -> np.ndarray:
        """Intensity ``exp(L̂)`` at ``t_us`` (relative scale without frames), float32 ``[H, W]``."""
        return np.exp(self.log_image(t_us)).astype(np.float32)


def reconstruct(stream: EventStream, times_us, *, settings: ReconstructionSettings | None = None, frames=None,
                frame_times_us=None, output: str = "log") -> np.ndarray:
    """Reconstructed images of a stream at each of ``times_us``.

    Parameters
    ----------
    stream : EventStream
    times_us : int or array_like of int, shape (N,)
        Non-decreasing read-out times (µs); every event before each time is used.
    settings : ReconstructionSettings, optional
    frames : ndarray, shape (M, H, W), optional
        APS frames (linear intensity) for the complementary filter.
    frame_times_us : array_like of int, shape (M,), optional
        Non-decreasing frame time stamps (µs); needed with ``frames``.
    output : {"log", "linear"}
        Log intensity L̂ or exp(L̂).

    Returns
    -------
    images : ndarray, shape (N, 1, H, W), or (1, H, W) for a scalar time, float32
        Single-channel images in the package's layout (what the matchers take).
    """
    if not isinstance(stream, EventStream):
        raise EventFormatError(f"stream: expected an EventStream, found {type(stream).__name__}")
    check_choice("output", output, ("log", "linear"))
    times = np.atleast_1d(np.asarray(times_us, dtype=np.int64))
    if times.ndim != 1 or times.size == 0 or (np.diff(times) < 0).any():
        raise EventFormatError(f"times_us: expected a non-empty, non-decreasing 1-D sequence, found {times_us!r}")
    if (frames is None) != (frame_times_us is None):
        raise ShapeError("frames and frame_times_us must be given together")
    if frames is None:
        frames_arr = np.zeros((0,) + stream.shape)
        ftimes = np.zeros(0, np.int64)
    else:
        frames_arr = np.asarray(frames)
        ftimes = np.atleast_1d(np.asarray(frame_times_us, dtype=np.int64))
        if frames_arr.ndim != 3 or frames_arr.shape[0] != ftimes.size or frames_arr.shape[1:] != stream.shape:
            raise ShapeError(f"frames: expected [M, H, W] = [{ftimes.size}, {stream.height}, {stream.width}], "
                             f"found {frames_arr.shape}")
        if (np.diff(ftimes) < 0).any():
            raise ShapeError("frame_times_us: must be non-decreasing")
    t0 = int(min(times[0], stream.t[0] if len(stream) else times[0], ftimes[0] if ftimes.size else times[0]))
    rec = IntensityReconstructor(stream.height, stream.width, settings=settings, t0_us=t0)
    out = np.empty((times.size,) + stream.shape, np.float32)
    cursor = 0
    fi = 0
    for k, t in enumerate(times):
        # interleave frames and events in time order up to t (events at exactly t excluded: half-open)
        while fi < ftimes.size and ftimes[fi] < t:
            end = stream.index_at(int(ftimes[fi]))
            rec.push(stream[cursor:end])
            cursor = end
            rec.push_frame(frames_arr[fi], int(ftimes[fi]))
            fi += 1
        end = stream.index_at(int(t))
        rec.push(stream[cursor:end])
        cursor = end
        out[k] = rec.log_image(int(t)) if output == "log" else rec.image(int(t))
    return out[:, None] if np.ndim(times_us) else out[:1]


def sgm_on_reconstruction(left: EventStream, right: EventStream, times_us, *,
                          settings: ReconstructionSettings | None = None, matcher: str = "opencv",
                          return_confidence: bool = False, **matcher_kwargs):
    """The paper's "SGM" baseline: semi-global matching on reconstructed intensity images.

    Both streams are reconstructed at ``times_us`` with :func:`reconstruct` (log
    intensity, mapped to uint8 by :func:`hybridstereo.representations.normalize_to_uint8`)
    and matched with OpenCV SGBM (``matcher="opencv"``, :func:`hybridstereo.sgm`) or the
    census matcher (``"census"``, :func:`hybridstereo.census_sgm`).

    Parameters
    ----------
    left, right : EventStream
    times_us : int or array_like of int
    settings : ReconstructionSettings, optional
    matcher : {"opencv", "census"}
    return_confidence : bool
    **matcher_kwargs
        Passed to the matcher (``max_disp``, ``mode``, ``block_size``, …).

    Returns
    -------
    disparity : ndarray, shape (H, W) or (N, H, W), float32
        NaN where there is no answer (plus confidence with ``return_confidence``).
    """
    from ._census import census_sgm
    from ._sgm import sgm

    check_choice("matcher", matcher, ("opencv", "census"))
    rec_l = reconstruct(left, times_us, settings=settings)
    rec_r = reconstruct(right, times_us, settings=settings)
    fn = sgm if matcher == "opencv" else census_sgm
    return fn(rec_l, rec_r, return_confidence=return_confidence, **matcher_kwargs)
