"""The :class:`Recording` every reader returns, and checks shared by the readers."""

from __future__ import annotations

import abc
import re
import warnings
from typing import Callable, Iterator, Sequence

import numpy as np

from ..events import EventStream
from ._errors import RecordingError, SensorSizeWarning, where


def check_sensor_size(sensor_size, path=None) -> tuple[int, int] | None:
    """Validate a ``(width, height)`` argument (``None`` passes through)."""
    if sensor_size is None:
        return None
    try:
        width, height = sensor_size
    except (TypeError, ValueError):
        raise RecordingError(f"{where(path)}sensor_size must be (width, height), got {sensor_size!r}") from None
    for name, v in (("width", width), ("height", height)):
        if not isinstance(v, (int, np.integer)) or isinstance(v, bool) or not 0 < int(v) <= 65535:
            raise RecordingError(f"{where(path)}sensor_size {name} must be an integer in [1, 65535], got {v!r}")
    return int(width), int(height)


_INT64_MIN, _INT64_MAX = -(2**63), 2**63 - 1


def check_time_base(path, camera, t_offset_us: int, first_t: int, last_t: int, what: str = "t_offset_us") -> None:
    """Raise :class:`RecordingError` unless absolute times ``t + t_offset_us`` (µs) of events in
    ``[first_t, last_t]`` all fit int64 (so no later shift wraps round to negative times)."""
    for t, name in ((first_t, "first"), (last_t, "last")):
        if not _INT64_MIN <= int(t) <= _INT64_MAX or not _INT64_MIN <= int(t) + int(t_offset_us) <= _INT64_MAX:
            raise RecordingError(
                f"{where(path)}camera '{camera}': {name} event t = {t} µs plus {what} = {t_offset_us} µs does not "
                "fit a signed 64-bit µs timestamp; the offset or the times are corrupted"
            )


def resolve_sensor_size(path, stored, argument, guess: Callable[[], tuple[int, int] | None],
                        *, stored_from: str = "the file") -> tuple[int, int]:
    """Sensor size from the file (``stored``), else ``argument``, else max coordinate + 1 (warns).

    Parameters
    ----------
    stored : (width, height) or None
        What the file, its calibration or its meta says.
    argument : (width, height) or None
        The caller's ``sensor_size``; it must agree with ``stored`` when both exist.
    guess : callable
        Returns ``(max x + 1, max y + 1)`` over all events, or ``None`` without events.
    """
    argument = check_sensor_size(argument, path)
    if stored is not None:
        stored = check_sensor_size(stored, path)
        if argument is not None and argument != stored:
            raise RecordingError(
                f"{where(path)}sensor_size={argument} disagrees with {stored_from}, which says "
                f"{stored[0]}x{stored[1]} (width x height); drop the argument or fix the file"
            )
        return stored
    if argument is not None:
        return argument
    guessed = guess()
    if guessed is None:
        raise RecordingError(
            f"{where(path)}the sensor size is stored nowhere and there are no events to guess it from; "
            "pass sensor_size=(width, height)"
        )
    warnings.warn(
        f"{where(path)}no sensor size stored; using max coordinate + 1 = {guessed[0]}x{guessed[1]} "
        "(pass sensor_size=(width, height) to set it)",
        SensorSizeWarning,
        stacklevel=3,
    )
    return guessed


def validate_events(events: np.ndarray, width: int, height: int, path, camera: str | None,
                    *, index_offset: int = 0) -> None:
    """Check coordinates, polarity and time order of a structured event array read from a file.

    Raises :class:`RecordingError` naming the file, the camera, the field and the
    first offending index (counted from the start of the camera's stream).
    """
    validate_fields(events["x"], events["y"], events["t"], events["p"], width, height, path, camera,
                    index_offset=index_offset)


def validate_fields(x, y, t, p, width: int, height: int, path, camera: str | None, *, index_offset: int = 0) -> None:
    """:func:`validate_events` on separate field arrays (fast path: one reduction per check)."""
    if t.size == 0:
        return
    label = f"{where(path)}camera '{camera}': " if camera is not None else where(path)
    for field, v, limit in (("x", x, width), ("y", y, height)):
        if v.max() >= limit:
            i = int(np.flatnonzero(v >= limit)[0])
            raise RecordingError(
                f"{label}field '{field}' has value {v[i]} at index {index_offset + i}, outside the "
                f"{width}x{height} sensor (pass the right sensor_size or fix the file)"
            )
    if p.max() > 1:
        i = int(np.flatnonzero(p > 1)[0])
        raise RecordingError(f"{label}field 'p' has value {p[i]} at index {index_offset + i}; expected 0 or 1")
    if t.size > 1:
        d = np.diff(t)
        if d.min() < 0:
            i = int(np.flatnonzero(d < 0)[0]) + 1
            raise RecordingError(
                f"{label}field 't' decreases at index {index_offset + i} ({t[i - 1]} -> {t[i]} µs); "
                "the file's events are not time-sorted"
            )


def side_of(name: str) -> str | None:
    """``"left"``/``"right"`` when a camera name or topic says so (``DAVIS346_LEFT``, ``/dvs/left/events``)."""
    is_left = bool(re.search(r"left", name, re.IGNORECASE))
    is_right = bool(re.search(r"right", name, re.IGNORECASE))
    if is_left == is_right:
        return None
    return "left" if is_left else "right"


#: Trigger records (external sync pulses, APS frame/exposure markers): t µs, type (DV TriggerType value).
TRIGGER_DTYPE = np.dtype([("t", np.int64), ("type", np.uint8)])


class CameraSource(abc.ABC):
    """One camera's events in a file, read on demand (internal interface of the readers).

    Subclasses set ``name``, ``width``, ``height`` and ``t_offset_us`` (absolute time of
    the file's own timestamps = raw t + ``t_offset_us``) and implement :meth:`read`.
    """

    name: str
    width: int
    height: int
    t_offset_us: int

    @abc.abstractmethod
    def read(self, start: int | None, end: int | None) -> np.ndarray:
        """Validated events with raw ``start <= t < end`` (``None`` = unbounded), dtype EVENT_DTYPE."""

    def frames(self) -> list[tuple[int, np.ndarray]]:
        """APS frames as ``(raw t_us, image)``; none by default."""
        return []

    def triggers(self) -> np.ndarray:
        """Trigger records with raw t (TRIGGER_DTYPE); none by default."""
        return np.empty(0, dtype=TRIGGER_DTYPE)

    def close(self) -> None:
        """Release file handles."""


class ArraySource(CameraSource):
    """A camera whose events are already in memory (validated once)."""

    def __init__(self, name: str, events: np.ndarray, width: int, height: int, t_offset_us: int = 0,
                 *, frames: Sequence[tuple[int, np.ndarray]] = (), path=None):
        validate_events(events, width, height, path, name)
        if events.size:
            check_time_base(path, name, t_offset_us, int(events["t"][0]), int(events["t"][-1]))
        if events.flags.writeable:
            events = events.view()
            events.flags.writeable = False
        self.name, self.width, self.height = name, int(width), int(height)
        self.t_offset_us = int(t_offset_us)
        self._events = events
        self._frames = list(frames)

    def read(self, start, end):
        t = self._events["t"]
        i0 = 0 if start is None else int(np.searchsorted(t, start, side="left"))
        i1 = t.size if end is None else int(np.searchsorted(t, end, side="left"))
        return self._events[i0:max(i0, i1)]

    def frames(self):
        return list(self._frames)


class Recording:
    """Events of one or more cameras on one time base, read lazily where the format allows.

    Every camera's timestamps are microseconds relative to :attr:`t_offset_us`:
    absolute time = ``stream.t + t_offset_us`` for every camera (DESIGN §2). The base
    is the earliest camera offset; cameras with a later offset are shifted onto it.

    Use :func:`hybridstereo.io.open` to get one. Recordings are context managers;
    :meth:`close` releases the files.
    """

    def __init__(self, path, sources: Sequence[CameraSource], *, t_offset_us: int | None = None,
                 format: str = ""):
        if not sources:
            raise RecordingError(f"{where(path)}the file holds no event stream")
        names = [s.name for s in sources]
        if len(set(names)) != len(names):
            raise RecordingError(f"{where(path)}camera names repeat: {names}")
        self._path = path
        self._format = format
        self._sources = {s.name: s for s in sources}
        self._cameras = tuple(names)
        self._t_offset_us = int(min(s.t_offset_us for s in sources) if t_offset_us is None else t_offset_us)
        self._aliases = {}
        sides = {}
        for n in names:
            side = side_of(n)
            if side is not None and side not in names:
                sides.setdefault(side, []).append(n)
        for side, matches in sides.items():
            if len(matches) == 1:
                self._aliases[side] = matches[0]

    # ------------------------------------------------------------------ description
    @property
    def path(self):
        """The file or folder this recording was read from."""
        return self._path

    @property
    def format(self) -> str:
        """Short name of the reader (``"dsec-h5"``, ``"aedat4"``, ...)."""
        return self._format

    @property
    def cameras(self) -> tuple[str, ...]:
        """Camera names in file order."""
        return self._cameras

    @property
    def t_offset_us(self) -> int:
        """Absolute time of t = 0 (µs): absolute time = ``stream.t + t_offset_us``."""
        return self._t_offset_us

    @property
    def sensor_size(self) -> tuple[int, int]:
        """``(width, height)`` in pixels, common to all cameras (see :meth:`camera_sensor_size`)."""
        sizes = {(s.width, s.height) for s in self._sources.values()}
        if len(sizes) != 1:
            raise RecordingError(
                f"{where(self._path)}cameras have different sensors {sorted(sizes)}; use camera_sensor_size(camera)"
            )
        return sizes.pop()

    def camera_sensor_size(self, camera: str) -> tuple[int, int]:
        """``(width, height)`` of one camera."""
        s = self._source(camera)
        return (s.width, s.height)

    def resolve_camera(self, camera: str) -> str:
        """The file's name for ``camera`` (``"left"``/``"right"`` resolve from names that contain them)."""
        if camera in self._sources:
            return camera
        if camera in self._aliases:
            return self._aliases[camera]
        raise RecordingError(
            f"{where(self._path)}no camera named {camera!r}; the recording has {list(self._cameras)}"
            + (f" (aliases {self._aliases})" if self._aliases else "")
        )

    def set_alias(self, alias: str, camera: str) -> None:
        """Let ``alias`` (e.g. ``"left"``) name ``camera`` (e.g. a serial ``DAVIS346_00000499``)."""
        if camera not in self._sources:
            raise RecordingError(f"{where(self._path)}no camera named {camera!r}; the recording has "
                                 f"{list(self._cameras)}")
        if alias in self._sources and alias != camera:
            raise RecordingError(f"{where(self._path)}{alias!r} is already a camera name")
        self._aliases[alias] = camera

    def _source(self, camera: str) -> CameraSource:
        return self._sources[self.resolve_camera(camera)]

    def _shift(self, source: CameraSource) -> int:
        return source.t_offset_us - self._t_offset_us

    def __repr__(self) -> str:
        return f"{type(self).__name__}({str(self._path)!r}, format={self._format!r}, cameras={list(self._cameras)})"

    # ------------------------------------------------------------------ data
    def events(self, camera: str, start_us: int | None = None, end_us: int | None = None) -> EventStream:
        """Events of ``camera`` with ``start_us <= t < end_us`` (µs on the recording's base).

        Only the needed part of the file is read where the format has an index
        (DSEC ``ms_to_idx``, AEDAT4 packets). ``None`` leaves a side open.
        """
        if start_us is not None and end_us is not None and end_us < start_us:
            raise RecordingError(f"{where(self._path)}window end {end_us} µs is before its start {start_us} µs")
        src = self._source(camera)
        shift = self._shift(src)
        raw = src.read(None if start_us is None else int(start_us) - shift,
                       None if end_us is None else int(end_us) - shift)
        if shift:
            raw = raw.copy()
            raw["t"] += np.int64(shift)
        return EventStream._wrap(raw, src.width, src.height)

    def frames(self, camera: str) -> list[tuple[int, np.ndarray]]:
        """APS frames of ``camera`` as ``(t_us, image uint8 [H, W])`` on the recording's base."""
        src = self._source(camera)
        shift = self._shift(src)
        return [(int(t) + shift, img) for t, img in src.frames()]

    def triggers(self, camera: str) -> np.ndarray:
        """Trigger records of ``camera`` (TRIGGER_DTYPE: ``t`` µs on the recording's base, ``type``).

        ``type`` is DV's TriggerType value (see :data:`hybridstereo.io.aedat4.TRIGGER_TYPES`);
        empty for formats without triggers.
        """
        src = self._source(camera)
        out = np.array(src.triggers(), dtype=TRIGGER_DTYPE, copy=True)
        out["t"] += np.int64(self._shift(src))
        return out

    def time_range_us(self, camera: str | None = None) -> tuple[int, int] | None:
        """``(first t, last t + 1)`` of one camera, or over all cameras; ``None`` without events."""
        cams = self._cameras if camera is None else (self.resolve_camera(camera),)
        lo, hi = None, None
        for c in cams:
            r = self._time_range_one(c)
            if r is None:
                continue
            lo = r[0] if lo is None else min(lo, r[0])
            hi = r[1] if hi is None else max(hi, r[1])
        return None if lo is None else (lo, hi)

    def _time_range_one(self, camera: str) -> tuple[int, int] | None:
        src = self._sources[camera]
        rng = getattr(src, "time_range", None)
        if rng is not None:
            raw = rng()
        else:
            ev = src.read(None, None)
            raw = None if ev.size == 0 else (int(ev["t"][0]), int(ev["t"][-1]) + 1)
        if raw is None:
            return None
        shift = self._shift(src)
        return (raw[0] + shift, raw[1] + shift)

    def iter_windows(self, camera: str, window_us: int, *, start_us: int | None = None,
                     end_us: int | None = None) -> Iterator[EventStream]:
        """Consecutive half-open windows of ``window_us`` covering the camera's events (bounded memory)."""
        if not isinstance(window_us, (int, np.integer)) or window_us <= 0:
            raise RecordingError(f"window_us must be a positive integer, got {window_us!r}")
        rng = self.time_range_us(camera)
        if rng is None:
            return
        t0 = rng[0] if start_us is None else int(start_us)
        t1 = rng[1] if end_us is None else int(end_us)
        for a in range(t0, t1, int(window_us)):
            yield self.events(camera, a, min(a + int(window_us), t1))

    def close(self) -> None:
        """Close the underlying files (idempotent)."""
        for s in self._sources.values():
            s.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False
