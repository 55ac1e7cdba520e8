"""DepthPipeline: disparity and depth at chosen times from a stereo recording or a live source."""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path
from typing import Iterator

import numpy as np

from ._calibration import calibration_format, read_calibration
from ._errors import RunError
from ._methods import AUTO_METHODS, RunMethod, build_method
from ._settings import RunSettings


@dataclasses.dataclass
class DepthFrame:
    """One output of a run.

    Attributes
    ----------
    index : int
        Output number (0, 1, ...).
    t_us : int
        Bin end time on the recording's time base (absolute µs = ``t_us + t_offset_us``).
    disparity : ndarray, shape (H, W), float32
        Rectified left-view disparity in px, NaN = no answer.
    depth_m : ndarray, shape (H, W), float32, or None
        Depth in metres (NaN = none); None without a calibration.
    confidence : ndarray, shape (H, W), float32, or None
        The method's confidence where it has one (0 where there is no answer).
    history_us : int
        Events available before ``t_us`` (from the first event of the input).
    short_history : bool
        ``history_us`` is below the history the method uses: the answer rests on less.
    latency_ms : float
        Event-to-depth latency: offline, reading + rectifying + matching; live, from the moment the
        events up to ``t_us`` had arrived to the map being out.
    compute_ms : float
        Reading, rectifying and matching time.
    """

    index: int
    t_us: int
    disparity: np.ndarray
    depth_m: np.ndarray | None
    confidence: np.ndarray | None
    history_us: int
    short_history: bool
    latency_ms: float
    compute_ms: float

    @property
    def density(self) -> float:
        """Fraction of pixels answered."""
        return float(np.isfinite(self.disparity).mean())


class RectifiedView:
    """The chosen left/right cameras of a source, rectified, with the run's meta.

    It offers what :meth:`hybridstereo.evaluation.StreamMethod.predict` reads —
    ``events("left"|"right", start_us, end_us)``, ``frames(camera)`` and ``meta`` — so a run
    computes what ``eval`` computes from the same events.
    """

    def __init__(self, source, left: str, right: str, rectifier=None, meta: dict | None = None):
        self.source = source
        self.names = {"left": left, "right": right}
        self.rectifier = rectifier
        self.meta = dict(meta or {})
        self.dropped = {"left": 0, "right": 0}

    def _side(self, camera: str) -> str:
        if camera not in self.names:
            raise RunError(f"camera must be 'left' or 'right', got {camera!r}")
        return camera

    def events(self, camera: str, start_us=None, end_us=None):
        side = self._side(camera)
        raw = self.source.events(self.names[side], start_us, end_us)
        if self.rectifier is None:
            return raw
        out, dropped = getattr(self.rectifier, side).rectify(raw)
        self.dropped[side] += int(dropped)
        return out

    def frames(self, camera: str):
        side = self._side(camera)
        if self.rectifier is not None:
            raise RunError("APS frames of a raw (distorted) recording cannot be rectified; use an events-only "
                           "method or a rectified recording")
        return self.source.frames(self.names[side])


def _match_camera(cameras, wanted: str, what: str, path) -> str:
    """The camera of ``cameras`` that ``wanted`` names: exactly, or by a unique serial/part of the name."""
    if wanted in cameras:
        return wanted
    hits = [c for c in cameras if wanted.lower() in c.lower()]
    if len(hits) == 1:
        return hits[0]
    why = "matches several" if hits else "matches none"
    raise RunError(f"{path}: {what} camera {wanted!r} {why} of the cameras there: {list(cameras)}")


def pick_cameras(recording, *, left: str | None = None, right: str | None = None,
                 calibration_names: tuple[str | None, str | None] = (None, None)) -> tuple[str, str]:
    """Names of the left and right cameras of ``recording``.

    In order: ``left``/``right`` (names, or serial numbers such as ``00000499``), the names
    ``"left"``/``"right"`` resolve to (``DAVIS346_LEFT``, ``/dvs/left/events``), the camera names
    a DV calibration stores. Raises :class:`RunError` listing the cameras when it cannot tell.
    """
    cameras = tuple(recording.cameras)
    path = getattr(recording, "path", "input")
    chosen = {}
    for side, wanted, from_calib in (("left", left, calibration_names[0]), ("right", right, calibration_names[1])):
        if wanted is not None:
            chosen[side] = _match_camera(cameras, wanted, side, path)
            continue
        try:
            chosen[side] = recording.resolve_camera(side)
            continue
        except (ValueError, KeyError):
            pass
        if from_calib is not None:
            hits = [c for c in cameras if c == from_calib or from_calib.lower() in c.lower()]
            if len(hits) == 1:
                chosen[side] = hits[0]
                continue
        raise RunError(f"{path}: cannot tell which camera is {side}: the input has {list(cameras)}"
                       + (f" and the calibration names {calibration_names[0]!r}/{calibration_names[1]!r}"
                          if any(calibration_names) else "")
                       + "; pass --left NAME --right NAME (names or serial numbers)")
    if chosen["left"] == chosen["right"]:
        raise RunError(f"{path}: left and right both name camera {chosen['left']!r}; the input has {list(cameras)}")
    return chosen["left"], chosen["right"]


def _open_source(source, settings):
    """(recording, owned): a path opens with :func:`hybridstereo.io.open`, ``tcp://`` with ``open_live``."""
    if isinstance(source, (str, Path)):
        text = str(source)
        if text.startswith("tcp://"):
            raise RunError("a live source needs both cameras: use hybridstereo.pipeline.open_live(left_url, "
                           "right_url) or run(..., right=URL)")
        from .. import io

        return io.open(source), True
    if not hasattr(source, "events") or not hasattr(source, "cameras"):
        raise RunError(f"source must be a path, a Recording or a LiveRecording, got {type(source).__name__}")
    return source, False


class DepthPipeline:
    """Disparity (and depth, with a calibration) of a stereo event source at chosen times.

    Parameters
    ----------
    source : path, Recording or LiveRecording
        Anything :func:`hybridstereo.io.open` reads, an open recording, or a live source from
        :func:`~hybridstereo.pipeline.open_live`.
    calibration : path or StereoCalibration, optional
        DSEC ``cam_to_cam.yaml``, Kalibr camchain, dv-processing JSON / DV XML. Without it the
        events are taken as rectified and only disparity is computed.
    settings : RunSettings, optional
        Keyword arguments override its fields (``DepthPipeline(path, method="census", rate_hz=10)``).
    left, right : str, optional
        Camera names or serials (default: from the names, else from the calibration).

    Use :meth:`process` for one time, iterate for the settings' times. The method, window and
    history are fixed at construction (``method="auto"`` times the candidates once here).

    Examples
    --------
    >>> from hybridstereo.pipeline import DepthPipeline  # doctest: +SKIP
    >>> with DepthPipeline("rec.aedat4", calibration="calib.json", method="census", rate_hz=10) as p:  # doctest: +SKIP
    ...     for frame in p:
    ...         print(frame.t_us, frame.density)
    """

    def __init__(self, source, *, calibration=None, settings: RunSettings | None = None, left: str | None = None,
                 right: str | None = None, **overrides):
        if settings is None:
            settings = RunSettings(**overrides)
        elif overrides:
            settings = dataclasses.replace(settings, **overrides)
        if not isinstance(settings, RunSettings):
            raise RunError(f"settings must be a RunSettings, got {type(settings).__name__}")
        self.settings = settings
        self.recording, self._owned = _open_source(source, settings)
        try:
            self._setup(calibration, left, right)
        except BaseException:
            self.close()
            raise

    # ------------------------------------------------------------------ set-up
    def _setup(self, calibration, left, right) -> None:
        from ..geometry import StereoCalibration, StereoRectifier

        s = self.settings
        calib_names = (None, None)
        self.calibration_info = None
        if calibration is not None and not isinstance(calibration, StereoCalibration):
            from ._calibration import calibration_camera_names

            if calibration_format(calibration) == "dv":
                calib_names = calibration_camera_names(calibration)
        self.left_name, self.right_name = pick_cameras(self.recording, left=left, right=right,
                                                       calibration_names=calib_names)
        sizes = {self.recording.camera_sensor_size(n) for n in (self.left_name, self.right_name)}
        if len(sizes) != 1:
            raise RunError(f"cameras {self.left_name} and {self.right_name} have different sensors {sorted(sizes)}")
        self.sensor_size = sizes.pop()
        if calibration is None:
            self.calibration = None
        elif isinstance(calibration, StereoCalibration):
            self.calibration = calibration
            self.calibration_info = {"path": None, "format": "object"}
        else:
            picks = {}
            if calibration_format(calibration) == "dv":  # pick the calibration's cameras by the input's names
                for side, name in (("left", self.left_name), ("right", self.right_name)):
                    if name in calib_names:
                        picks[side] = name
            self.calibration, self.calibration_info = read_calibration(calibration, **picks)
        if self.calibration is not None and self.calibration.size != self.sensor_size:
            raise RunError(f"the calibration is for {self.calibration.width}x{self.calibration.height} px but cameras "
                           f"{self.left_name}/{self.right_name} are {self.sensor_size[0]}x{self.sensor_size[1]}")
        if s.rectify == "yes" and self.calibration is None:
            raise RunError("rectify='yes' needs a calibration")
        rectify = self.calibration is not None and (
            s.rectify == "yes" or (s.rectify == "auto" and not self.calibration.is_rectified))
        self.rectifier = StereoRectifier(self.calibration) if rectify else None
        self.rectified_calibration = None if self.calibration is None else self.calibration.rectified()
        meta = dict(getattr(self.recording, "meta", None) or {})
        if s.f_mod_hz is not None:
            meta["projector_frequency_hz"] = float(s.f_mod_hz)
        self.meta = meta
        self.view = RectifiedView(self.recording, self.left_name, self.right_name, self.rectifier, meta)
        self.live = bool(getattr(self.recording, "is_live", False))
        if self.live:
            self.data_start_us, self.data_end_us = None, None
        else:
            ranges = [self.recording.time_range_us(n) for n in (self.left_name, self.right_name)]
            ranges = [r for r in ranges if r is not None]
            if not ranges:
                raise RunError(f"{self.recording.path}: cameras {self.left_name}/{self.right_name} have no events")
            self.data_start_us = min(r[0] for r in ranges)
            self.data_end_us = max(r[1] for r in ranges)
        self.auto_trials = None
        if s.method == "auto":
            self.method = self._choose_auto()
        else:
            self.method = self._build(s.method)

    def _build(self, name: str) -> RunMethod:
        s = self.settings
        return build_method(name, window_us=s.window_us, f_mod_known="projector_frequency_hz" in self.meta,
                            max_disp=s.max_disp, weights=s.weights, device=s.device, precision=s.precision)

    def _choose_auto(self) -> RunMethod:
        """The first of :data:`AUTO_METHODS` whose warm time per output fits the output period, else the fastest."""
        budget_ms = (self.settings.period_us or 50_000) / 1e3
        trials, built = [], {}
        for name in AUTO_METHODS:
            method = self._build(name)
            t = self._trial_time(method)
            ms = None
            if t is not None:
                method.predict(self.view, t)  # warm-up (JIT, buffers)
                start = time.perf_counter()
                method.predict(self.view, t)
                ms = (time.perf_counter() - start) * 1e3
            trials.append({"method": name, "ms": ms, "budget_ms": budget_ms})
            built[name] = method
            if ms is None or ms <= budget_ms:
                break
        self.auto_trials = trials
        fits = [tr for tr in trials if tr["ms"] is None or tr["ms"] <= budget_ms]
        pick = fits[0] if fits else min(trials, key=lambda tr: tr["ms"])
        return built[pick["method"]]

    def _trial_time(self, method: RunMethod) -> int | None:
        if self.live:
            return None  # a live source has nothing to time on yet: the first candidate is taken
        t = self.data_start_us + method.used_us
        return int(min(t, self.data_end_us))

    # ------------------------------------------------------------------ times
    @property
    def window_us(self) -> int:
        return self.method.window_us

    @property
    def t_offset_us(self) -> int:
        """Absolute time of t = 0 on the input's time base (µs)."""
        return int(getattr(self.recording, "t_offset_us", 0))

    def first_time_us(self, data_start_us: int | None = None) -> int:
        """The earliest output time with the method's needed history (µs)."""
        start = self.data_start_us if data_start_us is None else data_start_us
        return int(start + self.method.needed_us)

    def output_times(self) -> tuple[np.ndarray, dict]:
        """Output times of an offline run and what was left out: ``{"no_history": n, "after_end": n}``.

        With ``times_us``: the given times, less those before the needed history or after the
        last event. With a rate: ``start_us`` (default: the first time with the needed history)
        and every period up to ``end_us`` (default: the last event).
        """
        if self.live:
            raise RunError("a live source has no output times in advance; iterate the pipeline")
        s = self.settings
        first = self.first_time_us()
        end = self.data_end_us if s.end_us is None else min(int(s.end_us), self.data_end_us)
        if s.times_us is not None:
            times = np.asarray(s.times_us, dtype=np.int64)
            lo = times >= max(first, s.start_us if s.start_us is not None else first)
            hi = times <= end
            kept = times[lo & hi]
            return kept, {"no_history": int((~lo).sum()), "after_end": int((lo & ~hi).sum())}
        start = first if s.start_us is None else int(s.start_us)
        grid = np.arange(start, end + 1, s.period_us, dtype=np.int64)
        early = grid < first
        return grid[~early], {"no_history": int(early.sum()), "after_end": 0}

    # ------------------------------------------------------------------ outputs
    def process(self, t_us: int, *, index: int = 0, arrived: float | None = None) -> DepthFrame:
        """The output at ``t_us`` (events ``[t − used history, t)``).

        ``arrived``: ``time.perf_counter()`` when the events up to ``t_us`` were in (live); the
        latency counts from then, else from the start of this call.
        """
        from ..geometry import disparity_to_depth

        t_us = int(t_us)
        start = time.perf_counter()
        disparity, confidence = self.method.predict(self.view, t_us)
        done = time.perf_counter()
        disparity = np.asarray(disparity, dtype=np.float32)
        if disparity.shape != (self.sensor_size[1], self.sensor_size[0]):
            raise RunError(f"method {self.method.name} returned shape {disparity.shape}, expected "
                           f"{(self.sensor_size[1], self.sensor_size[0])}")
        depth = None
        if self.rectified_calibration is not None:
            c = self.rectified_calibration
            depth = disparity_to_depth(disparity, focal_px=c.focal_px, baseline_m=c.baseline_m)
        data_start = self.data_start_us if self.data_start_us is not None else self.recording.first_time_us()
        history = max(0, t_us - int(data_start if data_start is not None else t_us))
        compute_ms = (done - start) * 1e3
        latency_ms = compute_ms if arrived is None else (done - arrived) * 1e3
        return DepthFrame(index, t_us, disparity, depth, confidence, int(history), bool(history < self.method.used_us),
                          float(latency_ms), float(compute_ms))

    def __iter__(self) -> Iterator[DepthFrame]:
        if self.live:
            from ._live import iterate_live

            yield from iterate_live(self)
            return
        times, _ = self.output_times()
        for k, t in enumerate(times):
            yield self.process(int(t), index=k)

    def describe(self) -> dict:
        """Input, cameras, calibration and method as ``run.json`` stores them."""
        rec = self.recording
        c = self.rectified_calibration
        out = {
            "input": {"path": str(getattr(rec, "path", "")), "format": getattr(rec, "format", ""),
                      "cameras": list(rec.cameras), "left": self.left_name, "right": self.right_name,
                      "sensor_size": list(self.sensor_size), "live": self.live},
            "t_offset_us": self.t_offset_us,
            "calibration": None,
            "method": self.method.describe(),
            "auto_trials": self.auto_trials,
            "meta": self.meta,
        }
        if c is not None:
            raw = self.calibration
            out["calibration"] = {**(self.calibration_info or {}), "rectified_input": bool(raw.is_rectified),
                                  "rectify": self.rectifier is not None, "focal_px": c.focal_px,
                                  "baseline_m": c.baseline_m, "P1": raw.P1.tolist(), "P2": raw.P2.tolist(),
                                  "Q": raw.Q.tolist(), "frame": "rectified left camera"}
        return out

    def close(self) -> None:
        """Close the input when this pipeline opened it."""
        if self._owned and hasattr(self.recording, "close"):
            self.recording.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False
