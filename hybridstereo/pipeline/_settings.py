"""RunSettings: what ``hybridstereo run`` computes and writes (the CLI only maps flags onto it)."""

from __future__ import annotations

import dataclasses
import math

from ._errors import RunError

#: Outputs a run can write (each optional); ``timestamps.txt`` and ``run.json`` are always written.
OUTPUTS = ("disparity", "depth", "confidence", "figures", "video")
RECTIFY_MODES = ("auto", "yes", "no")
PRECISIONS = ("auto", "fp32", "bf16")
#: Output rate when neither ``rate_hz`` nor ``times_us`` is given (Hz).
DEFAULT_RATE_HZ = 20.0


def _positive_int(name, value, *, allow_none=True):
    if value is None and allow_none:
        return None
    if isinstance(value, bool) or not isinstance(value, int) or value <= 0:
        raise RunError(f"{name} must be a positive integer, got {value!r}")
    return int(value)


def _positive_float(name, value, *, allow_none=True):
    if value is None and allow_none:
        return None
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise RunError(f"{name} must be a positive number, got {value!r}") from None
    if isinstance(value, bool) or not math.isfinite(v) or v <= 0:
        raise RunError(f"{name} must be a finite number > 0, got {value!r}")
    return v


@dataclasses.dataclass(frozen=True)
class RunSettings:
    """Settings of a depth run (:class:`~hybridstereo.pipeline.DepthPipeline`, :func:`~hybridstereo.run`).

    Attributes
    ----------
    method : str
        A method of :data:`hybridstereo.evaluation.METHOD_NAMES`, or ``"auto"``: the first of
        :data:`~hybridstereo.pipeline.AUTO_METHODS` that keeps up with ``rate_hz`` here.
    rate_hz : float, optional
        Outputs per second of recording time (default :data:`DEFAULT_RATE_HZ` when ``times_us``
        is not given either).
    times_us : tuple of int, optional
        Explicit output (bin end) times in µs on the recording's time base; excludes ``rate_hz``.
    window_us : int, optional
        Bin length in µs; None = the method's own (networks: the training window stored in the
        weights, else 50 ms; classical: 50 ms). Never derived from the output rate.
    start_us, end_us : int, optional
        Output times are within ``[start_us, end_us]`` (recording time base; default: from the
        first time the method's needed history is there to the last event).
    f_mod_hz : float, optional
        Projector modulation frequency; None = the recording's meta, else estimated from events.
    max_disp : int
        Search range of the classical matchers in px (the networks keep their own).
    max_depth_m : float
        Top of the depth colour range in figures and the video (m).
    rectify : {"auto", "yes", "no"}
        ``auto``: rectify the events when a calibration is given and is not already rectified;
        ``yes``: always through the calibration's tables (a calibration is required); ``no``: the
        events are taken as rectified (the calibration then only gives depth).
    device, precision : str
        Where and how the networks run (see :func:`hybridstereo.resolve_precision`).
    weights : str, optional
        Weights file of a learned method (default: the shipped weights).
    outputs : tuple of str
        Which of :data:`OUTPUTS` to write.
    figure_every : int
        Draw a figure (and a video frame) for every n-th output.
    realtime : bool
        Live sources: skip outputs when processing falls behind the camera (events are never
        skipped); offline inputs ignore it.
    disconnect_timeout_s : float
        Live sources: the run ends when every camera has been disconnected this long (s).
    """

    method: str = "auto"
    rate_hz: float | None = None
    times_us: tuple[int, ...] | None = None
    window_us: int | None = None
    start_us: int | None = None
    end_us: int | None = None
    f_mod_hz: float | None = None
    max_disp: int = 96
    max_depth_m: float = 5.0
    rectify: str = "auto"
    device: str = "cpu"
    precision: str = "auto"
    weights: str | None = None
    outputs: tuple[str, ...] = OUTPUTS
    figure_every: int = 1
    realtime: bool = True
    disconnect_timeout_s: float = 2.0

    def __post_init__(self):
        def setf(name, value):
            object.__setattr__(self, name, value)

        if not isinstance(self.method, str) or not self.method:
            raise RunError(f"method must be a method name or 'auto', got {self.method!r}")
        setf("rate_hz", _positive_float("rate_hz", self.rate_hz))
        if self.times_us is not None:
            if self.rate_hz is not None:
                raise RunError("give rate_hz or times_us, not both")
            try:
                times = tuple(int(t) for t in self.times_us)
            except (TypeError, ValueError):
                raise RunError(f"times_us must be integers (µs), got {self.times_us!r}") from None
            if not times:
                raise RunError("times_us is empty; give at least one output time (µs)")
            bad = [i for i in range(1, len(times)) if times[i] <= times[i - 1]]
            if bad:
                i = bad[0]
                raise RunError(f"times_us must increase: times_us[{i}] = {times[i]} µs follows {times[i - 1]} µs")
            setf("times_us", times)
        setf("window_us", _positive_int("window_us", self.window_us))
        for name in ("start_us", "end_us"):
            v = getattr(self, name)
            if v is not None and (isinstance(v, bool) or not isinstance(v, int)):
                raise RunError(f"{name} must be an integer (µs), got {v!r}")
        if self.start_us is not None and self.end_us is not None and self.end_us < self.start_us:
            raise RunError(f"end_us = {self.end_us} µs is before start_us = {self.start_us} µs")
        setf("f_mod_hz", _positive_float("f_mod_hz", self.f_mod_hz))
        _positive_int("max_disp", self.max_disp, allow_none=False)
        setf("max_depth_m", _positive_float("max_depth_m", self.max_depth_m, allow_none=False))
        if self.rectify not in RECTIFY_MODES:
            raise RunError(f"rectify must be one of {', '.join(RECTIFY_MODES)}, got {self.rectify!r}")
        if self.precision not in PRECISIONS:
            raise RunError(f"precision must be one of {', '.join(PRECISIONS)}, got {self.precision!r}")
        outputs = tuple(self.outputs)
        unknown = [o for o in outputs if o not in OUTPUTS]
        if unknown:
            raise RunError(f"unknown outputs {unknown}; choose from {', '.join(OUTPUTS)}")
        setf("outputs", outputs)
        _positive_int("figure_every", self.figure_every, allow_none=False)
        setf("disconnect_timeout_s", _positive_float("disconnect_timeout_s", self.disconnect_timeout_s,
                                                     allow_none=False))

    @property
    def period_us(self) -> int | None:
        """Spacing of the output times in µs (None with ``times_us``)."""
        if self.times_us is not None:
            return None
        return max(1, int(round(1e6 / (self.rate_hz or DEFAULT_RATE_HZ))))

    def as_dict(self) -> dict:
        """JSON-able settings for ``run.json`` (``times_us`` summarised by its count)."""
        out = dataclasses.asdict(self)
        if self.times_us is not None:
            out["times_us"] = {"count": len(self.times_us), "first": self.times_us[0], "last": self.times_us[-1]}
        out["outputs"] = list(self.outputs)
        return out
