"""EventStream: a time-sorted, read-only array of events with its sensor size."""

from __future__ import annotations

from typing import Sequence

import numpy as np

from .._errors import EventFormatError
from ._dtype import EVENT_DTYPE, FIELD_ALIASES

_T_SCALE_TO_US = {"us": 1, "ms": 1_000, "s": 1_000_000, "ns": None}
_POLARITY_CONVENTIONS = ("01", "pm1", "bool")


def _where(source: str | None) -> str:
    return f"{source}: " if source else ""


def _first_bad(mask: np.ndarray) -> int:
    return int(np.flatnonzero(mask)[0])


def _as_integer_field(values, field: str, source: str | None) -> np.ndarray:
    """Return ``values`` as int64, refusing non-integral floats or non-numbers."""
    arr = np.asarray(values)
    if arr.ndim != 1:
        raise EventFormatError(f"{_where(source)}field '{field}' must be 1-D, found shape {arr.shape}")
    if arr.dtype.kind in "iub":
        if arr.dtype.kind == "u" and arr.dtype.itemsize == 8 and arr.size and arr.max() > np.iinfo(np.int64).max:
            i = _first_bad(arr > np.iinfo(np.int64).max)
            raise EventFormatError(f"{_where(source)}field '{field}' value {arr[i]} at index {i} does not fit int64")
        return arr.astype(np.int64, copy=False)
    if arr.dtype.kind == "f":
        bad = ~np.isfinite(arr) | (arr != np.round(arr))
        if bad.any():
            i = _first_bad(bad)
            raise EventFormatError(
                f"{_where(source)}field '{field}' has non-integral value {arr[i]} at index {i}; "
                "pixel coordinates must be whole numbers"
            )
        if arr.size and np.abs(arr).max() >= 2**62:
            i = _first_bad(np.abs(arr) >= 2**62)
            raise EventFormatError(f"{_where(source)}field '{field}' value {arr[i]} at index {i} does not fit int64")
        return arr.astype(np.int64)
    raise EventFormatError(f"{_where(source)}field '{field}' has dtype {arr.dtype}, expected numbers")


def _convert_time(t, t_unit: str, t_offset_us: int, source: str | None) -> np.ndarray:
    if t_unit not in _T_SCALE_TO_US:
        raise EventFormatError(f"{_where(source)}t_unit must be one of {sorted(_T_SCALE_TO_US)}, got {t_unit!r}")
    arr = np.asarray(t)
    if arr.ndim != 1:
        raise EventFormatError(f"{_where(source)}field 't' must be 1-D, found shape {arr.shape}")
    if t_unit == "us":
        t_us = _as_integer_field(arr, "t", source)
    else:
        if arr.dtype.kind not in "iuf":
            raise EventFormatError(f"{_where(source)}field 't' has dtype {arr.dtype}, expected numbers")
        f = arr.astype(np.float64)
        bad = ~np.isfinite(f)
        if bad.any():
            i = _first_bad(bad)
            raise EventFormatError(f"{_where(source)}field 't' has non-finite value {arr[i]} at index {i}")
        scaled = f / 1_000.0 if t_unit == "ns" else f * _T_SCALE_TO_US[t_unit]
        if scaled.size and np.abs(scaled).max() >= 2**62:
            i = _first_bad(np.abs(scaled) >= 2**62)
            raise EventFormatError(f"{_where(source)}field 't' value {arr[i]} at index {i} does not fit int64 µs")
        t_us = np.round(scaled).astype(np.int64)
    if t_offset_us:
        t_us = t_us + np.int64(t_offset_us)
    return t_us


def _convert_polarity(p, polarity: str, source: str | None) -> np.ndarray:
    if polarity not in _POLARITY_CONVENTIONS:
        raise EventFormatError(
            f"{_where(source)}polarity must be one of {_POLARITY_CONVENTIONS}, got {polarity!r}"
        )
    arr = np.asarray(p)
    if arr.ndim != 1:
        raise EventFormatError(f"{_where(source)}field 'p' must be 1-D, found shape {arr.shape}")
    if polarity == "bool":
        if arr.dtype != np.bool_:
            raise EventFormatError(f"{_where(source)}polarity='bool' needs a bool array, found dtype {arr.dtype}")
        return arr.astype(np.uint8)
    if arr.dtype == np.bool_:
        if polarity == "pm1":
            raise EventFormatError(f"{_where(source)}polarity='pm1' needs values -1/+1, found a bool array")
        return arr.astype(np.uint8)
    values = _as_integer_field(arr, "p", source)
    allowed = (0, 1) if polarity == "01" else (-1, 1)
    bad = (values != allowed[0]) & (values != allowed[1])
    if bad.any():
        i = _first_bad(bad)
        hint = " (pass polarity='pm1' for -1/+1 data)" if values[i] == -1 else ""
        raise EventFormatError(
            f"{_where(source)}field 'p' has value {values[i]} at index {i}; "
            f"polarity={polarity!r} allows {allowed}{hint}"
        )
    return (values > 0).astype(np.uint8)


def _resolve_size(width, height, sensor_size, source: str | None) -> tuple[int, int]:
    """``(width, height)`` from the two arguments or from ``sensor_size`` (W, H) / tonic's (W, H, P)."""
    if sensor_size is None:
        if width is None or height is None:
            raise EventFormatError(f"{_where(source)}give width= and height= (pixels) or sensor_size=(width, height)")
        return _check_sensor(width, height, source)
    if width is not None or height is not None:
        raise EventFormatError(f"{_where(source)}give either width/height or sensor_size, not both")
    size = tuple(sensor_size) if isinstance(sensor_size, (tuple, list, np.ndarray)) else ()
    if len(size) not in (2, 3):
        raise EventFormatError(
            f"{_where(source)}sensor_size must be (width, height) or tonic's (width, height, polarities), "
            f"got {sensor_size!r}"
        )
    return _check_sensor(size[0], size[1], source)


def structured_fields(events: np.ndarray, source: str | None = None) -> dict[str, np.ndarray]:
    """The x, y, t, p field views of a structured array, found by :data:`FIELD_ALIASES` (no copies).

    Fields with other names are ignored; a missing field, or one named twice (``t`` and
    ``timestamp``), raises :class:`EventFormatError`.
    """
    arr = np.asarray(events)
    if arr.dtype.names is None:
        raise EventFormatError(
            f"{_where(source)}events must be a structured array with fields x, y, t, p (or another library's "
            f"names for them), found dtype {arr.dtype}"
        )
    if arr.ndim != 1:
        raise EventFormatError(f"{_where(source)}events must be 1-D, found shape {arr.shape}")
    found: dict[str, str] = {}
    for name in arr.dtype.names:
        key = FIELD_ALIASES.get(name.lower())
        if key is None:
            continue
        if key in found:
            raise EventFormatError(
                f"{_where(source)}fields {found[key]!r} and {name!r} both name '{key}'; drop one of them"
            )
        found[key] = name
    missing = [k for k in "xytp" if k not in found]
    if missing:
        raise EventFormatError(
            f"{_where(source)}structured array lacks fields {missing} (has {list(arr.dtype.names)}; "
            f"recognised names: {sorted(FIELD_ALIASES)})"
        )
    return {k: arr[found[k]] for k in "xytp"}


def _one_of(source: str | None, field: str, **given):
    """The one non-``None`` array among the names of one field (ours and other libraries')."""
    named = [k for k, v in given.items() if v is not None]
    if len(named) != 1:
        found = "none of them" if not named else " and ".join(named)
        raise EventFormatError(f"{_where(source)}field '{field}': give exactly one of {list(given)}, found {found}")
    return given[named[0]]


def _check_sensor(width, height, source: str | None) -> tuple[int, int]:
    for name, v in (("width", width), ("height", height)):
        if not isinstance(v, (int, np.integer)) or isinstance(v, bool) or not 0 < int(v) <= 65535:
            raise EventFormatError(f"{_where(source)}{name} must be an integer in [1, 65535], got {v!r}")
    return int(width), int(height)


def _check_coordinate(values: np.ndarray, field: str, limit: int, source: str | None) -> None:
    bad = (values < 0) | (values >= limit)
    if bad.any():
        i = _first_bad(bad)
        side = "width" if field == "x" else "height"
        raise EventFormatError(
            f"{_where(source)}field '{field}' has value {values[i]} at index {i}, outside the sensor "
            f"({side} {limit}: valid range [0, {limit - 1}])"
        )


def _check_sorted(t: np.ndarray, source: str | None) -> None:
    if t.size > 1:
        bad = t[1:] < t[:-1]
        if bad.any():
            i = _first_bad(bad) + 1
            raise EventFormatError(
                f"{_where(source)}field 't' decreases at index {i} ({t[i - 1]} -> {t[i]} µs); "
                "events must be time-sorted (sort them stably by t first)"
            )


class EventStream:
    """Time-sorted events of one camera with its sensor size.

    The events are a read-only structured array of :data:`EVENT_DTYPE`
    (``t``: int64 µs; ``x``, ``y``: uint16 pixels; ``p``: uint8 0 OFF / 1 ON; a 16-byte
    aligned record, so ``torch.from_numpy(stream.x)`` is a view). Slicing by
    time is a binary search and returns views, so windows cost O(log n).

    Build streams with :meth:`from_arrays` (checked and converted) or
    :meth:`from_structured`; ``EventStream(events, width, height)`` validates too.
    """

    __slots__ = ("_events", "_width", "_height")

    def __init__(self, events: np.ndarray, width: int, height: int, *, source: str | None = None):
        width, height = _check_sensor(width, height, source)
        arr = np.asarray(events)
        if arr.dtype != EVENT_DTYPE:
            raise EventFormatError(
                f"{_where(source)}events must have dtype {EVENT_DTYPE}, found {arr.dtype}; "
                "use EventStream.from_structured (any field layout or names) or from_arrays to convert"
            )
        if arr.ndim != 1:
            raise EventFormatError(f"{_where(source)}events must be 1-D, found shape {arr.shape}")
        _check_coordinate(arr["x"], "x", width, source)
        _check_coordinate(arr["y"], "y", height, source)
        bad_p = arr["p"] > 1
        if bad_p.any():
            i = _first_bad(bad_p)
            raise EventFormatError(f"{_where(source)}field 'p' has value {arr['p'][i]} at index {i}; expected 0 or 1")
        _check_sorted(arr["t"], source)
        self._init_unchecked(arr, width, height)

    def _init_unchecked(self, events: np.ndarray, width: int, height: int) -> None:
        if events.flags.writeable:
            events = events.view()
            events.flags.writeable = False
        self._events = events
        self._width = width
        self._height = height

    @classmethod
    def _wrap(cls, events: np.ndarray, width: int, height: int) -> "EventStream":
        """Wrap an already validated structured array (internal, no checks)."""
        obj = cls.__new__(cls)
        obj._init_unchecked(events, width, height)
        return obj

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_arrays(
        cls,
        *,
        x,
        y,
        t=None,
        p=None,
        width: int | None = None,
        height: int | None = None,
        t_unit: str = "us",
        polarity="01",
        t_offset_us: int = 0,
        swap_xy: bool = False,
        source: str | None = None,
        sensor_size=None,
        timestamp=None,
        on=None,
    ) -> "EventStream":
        """Build a stream from per-field arrays, converting only named conventions.

        Parameters
        ----------
        x, y : array_like, shape (n,)
            Column and row in pixels (integers; integral floats accepted).
        t : array_like, shape (n,)
            Timestamps in ``t_unit`` (``"us"`` integers by default; ``"s"``, ``"ms"``,
            ``"ns"`` are converted to µs with rounding). ``timestamp=`` (dv-processing's
            name) is the same field.
        p : array_like, shape (n,)
            Polarity in the named convention. ``on=`` (faery's bool field) is the same field.
        polarity : {"01", "pm1", "bool"} or array_like
            The convention of ``p``: ``"01"`` (0 OFF, 1 ON; bool arrays too), ``"pm1"`` (-1/+1)
            or ``"bool"`` (a bool array only). An array here is dv-processing's ``polarity``
            field (0/1) and stands for ``p``.
        width, height : int
            Sensor size in pixels; or ``sensor_size=(width, height)`` (tonic's
            ``(width, height, polarities)`` too).
        t_offset_us : int
            Added to every timestamp (e.g. DSEC's uint32 ``t`` plus ``t_offset``).
        swap_xy : bool
            The source stores rows in ``x`` and columns in ``y``.
        source : str, optional
            File or argument name used in error messages.

        Raises
        ------
        EventFormatError
            Lengths differ, values do not fit, coordinates leave the sensor, t decreases, or a
            field is given twice (``t`` and ``timestamp``; ``p``, ``on`` and a ``polarity`` array).
        """
        width, height = _resolve_size(width, height, sensor_size, source)
        if not isinstance(polarity, str):  # dv-processing's field name: polarity=<0/1 array>
            p = _one_of(source, "p", p=p, on=on, polarity=polarity)
            polarity = "01"
        else:
            p = _one_of(source, "p", p=p, on=on)
        t = _one_of(source, "t", t=t, timestamp=timestamp)
        if swap_xy:
            x, y = y, x
        xs = _as_integer_field(x, "x", source)
        ys = _as_integer_field(y, "y", source)
        ts = _convert_time(t, t_unit, t_offset_us, source)
        ps = _convert_polarity(p, polarity, source)
        n = xs.size
        for name, arr in (("y", ys), ("t", ts), ("p", ps)):
            if arr.size != n:
                raise EventFormatError(
                    f"{_where(source)}field '{name}' has {arr.size} values but 'x' has {n}; all fields must match"
                )
        _check_coordinate(xs, "x", width, source)
        _check_coordinate(ys, "y", height, source)
        _check_sorted(ts, source)
        events = np.empty(n, dtype=EVENT_DTYPE)
        events["x"] = xs
        events["y"] = ys
        events["t"] = ts
        events["p"] = ps
        return cls._wrap(events, width, height)

    @classmethod
    def from_structured(
        cls,
        events: np.ndarray,
        width: int | None = None,
        height: int | None = None,
        *,
        sensor_size=None,
        t_unit: str = "us",
        polarity: str = "01",
        t_offset_us: int = 0,
        source: str | None = None,
    ) -> "EventStream":
        """A stream from any structured event array, in one call (always a copy; the input is untouched).

        Field names are matched by :data:`~hybridstereo.events.FIELD_ALIASES`, so these go in as they come:
        an array of :data:`EVENT_DTYPE` or of the old packed :data:`PACKED_EVENT_DTYPE`;
        dv-processing's ``EventStore.numpy()`` (``timestamp`` int64 µs, ``x``/``y`` int16,
        ``polarity`` int8); faery's arrays (``t`` uint64 µs, ``on`` bool); tonic's (``x, y, t, p``
        in any order and integer or bool types). Only the conventions the caller names are
        converted (``t_unit``, ``polarity``, ``t_offset_us``: see :meth:`from_arrays`); a size is
        ``width, height`` or ``sensor_size`` ((W, H) or tonic's (W, H, P)).

        Examples
        --------
        >>> import numpy as np
        >>> dv = np.zeros(2, dtype=[("timestamp", "<i8"), ("x", "<i2"), ("y", "<i2"), ("polarity", "i1")])
        >>> dv["timestamp"], dv["x"], dv["polarity"] = [10, 20], [3, 5], [1, 0]
        >>> EventStream.from_structured(dv, sensor_size=(346, 260)).t.tolist()
        [10, 20]
        """
        arr = np.asarray(events)
        plain = arr.dtype == EVENT_DTYPE and t_unit == "us" and polarity == "01" and not t_offset_us
        if plain:
            width, height = _resolve_size(width, height, sensor_size, source)
            return cls(arr.copy(), width, height, source=source)
        fields = structured_fields(arr, source)
        return cls.from_arrays(**fields, width=width, height=height, sensor_size=sensor_size, t_unit=t_unit,
                               polarity=polarity, t_offset_us=t_offset_us, source=source)

    @classmethod
    def empty(cls, width: int, height: int) -> "EventStream":
        """A valid stream with no events."""
        width, height = _check_sensor(width, height, None)
        return cls._wrap(np.empty(0, dtype=EVENT_DTYPE), width, height)

    @classmethod
    def concatenate(cls, streams: Sequence["EventStream"]) -> "EventStream":
        """Merge streams of one sensor into one time-sorted stream.

        The merge is stable: for equal timestamps, events keep the order of
        ``streams`` and their order within each stream.
        """
        streams = list(streams)
        if not streams:
            raise EventFormatError("concatenate needs at least one stream")
        width, height = streams[0].width, streams[0].height
        for i, s in enumerate(streams):
            if not isinstance(s, EventStream):
                raise EventFormatError(f"concatenate: item {i} is {type(s).__name__}, not EventStream")
            if (s.width, s.height) != (width, height):
                raise EventFormatError(
                    f"concatenate: stream {i} has sensor {s.width}x{s.height}, expected {width}x{height}"
                )
        events = np.concatenate([s._events for s in streams])
        t = events["t"]
        if t.size > 1 and (t[1:] < t[:-1]).any():
            events = events[np.argsort(t, kind="stable")]
        return cls._wrap(events, width, height)

    # ------------------------------------------------------------------ fields
    @property
    def events(self) -> np.ndarray:
        """Read-only structured array, shape (n,), dtype :data:`EVENT_DTYPE`."""
        return self._events

    @property
    def x(self) -> np.ndarray:
        """Columns in pixels, uint16, read-only."""
        return self._events["x"]

    @property
    def y(self) -> np.ndarray:
        """Rows in pixels, uint16, read-only."""
        return self._events["y"]

    @property
    def t(self) -> np.ndarray:
        """Timestamps in µs, int64, read-only."""
        return self._events["t"]

    @property
    def p(self) -> np.ndarray:
        """Polarity, uint8, 0 = OFF, 1 = ON, read-only."""
        return self._events["p"]

    @property
    def width(self) -> int:
        return self._width

    @property
    def height(self) -> int:
        return self._height

    @property
    def shape(self) -> tuple[int, int]:
        """Image shape ``(height, width)`` of the sensor (a ``shape`` is (H, W); a ``size`` is (W, H))."""
        return (self._height, self._width)

    @property
    def sensor_size(self) -> tuple[int, int]:
        """Sensor size ``(width, height)`` in pixels, as :attr:`Recording.sensor_size` and ``DAVIS346_SIZE``."""
        return (self._width, self._height)

    def __len__(self) -> int:
        return self._events.shape[0]

    def __repr__(self) -> str:
        span = f", t=[{self.t[0]}, {self.t[-1]}] µs" if len(self) else ""
        return f"EventStream(n={len(self)}, sensor={self._width}x{self._height}{span})"

    def __getitem__(self, index) -> "EventStream":
        """Slice (a view), boolean mask or sorted integer index (copies)."""
        if isinstance(index, slice):
            if index.step not in (None, 1):
                raise EventFormatError("EventStream slices must have step 1 to stay time-sorted")
            return EventStream._wrap(self._events[index], self._width, self._height)
        index = np.asarray(index)
        if index.dtype == np.bool_:
            if index.shape != (len(self),):
                raise EventFormatError(f"boolean mask has shape {index.shape}, expected ({len(self)},)")
            return EventStream._wrap(self._events[index], self._width, self._height)
        if index.dtype.kind in "iu" and index.ndim == 1:
            if index.size > 1 and (np.diff(index) < 0).any():
                raise EventFormatError("integer index must be non-decreasing to keep the stream time-sorted")
            return EventStream._wrap(self._events[index], self._width, self._height)
        raise EventFormatError(f"cannot index an EventStream with {type(index).__name__} of dtype {index.dtype}")

    def equals(self, other: "EventStream") -> bool:
        """True when both streams have the same sensor and identical events."""
        return (
            isinstance(other, EventStream)
            and (self._width, self._height) == (other._width, other._height)
            and np.array_equal(self._events, other._events)
        )

    # ------------------------------------------------------------------ time
    @property
    def t_start_us(self) -> int | None:
        """Timestamp of the first event (µs), ``None`` when empty."""
        return int(self.t[0]) if len(self) else None

    @property
    def t_end_us(self) -> int | None:
        """Timestamp of the last event (µs), ``None`` when empty."""
        return int(self.t[-1]) if len(self) else None

    def index_at(self, t_us) -> np.ndarray | int:
        """First index whose timestamp is ≥ ``t_us`` (scalar or array; O(log n) each)."""
        out = np.searchsorted(self.t, t_us, side="left")
        return int(out) if np.ndim(out) == 0 else out

    def window(self, start_us: int, end_us: int) -> "EventStream":
        """Events with ``start_us <= t < end_us`` (half-open; a view)."""
        if end_us < start_us:
            raise EventFormatError(f"window end {end_us} µs is before its start {start_us} µs")
        i0, i1 = np.searchsorted(self.t, [start_us, end_us], side="left")
        return EventStream._wrap(self._events[i0:i1], self._width, self._height)

    def bin_bounds(self, times_us, window_us: int) -> np.ndarray:
        """Index bounds of the bins *ending* at ``times_us``.

        Bin k holds events with ``times_us[k] - window_us <= t < times_us[k]``.

        Returns
        -------
        bounds : ndarray, shape (N, 2), int64
            ``[start, end)`` indices into this stream per bin.
        """
        ends = np.atleast_1d(np.asarray(times_us, dtype=np.int64))
        if ends.ndim != 1:
            raise EventFormatError(f"times_us must be a scalar or 1-D, found shape {ends.shape}")
        if not window_us > 0:
            raise EventFormatError(f"window_us must be positive, got {window_us}")
        starts = ends - np.int64(window_us)
        return np.stack(
            [np.searchsorted(self.t, starts, side="left"), np.searchsorted(self.t, ends, side="left")], axis=1
        ).astype(np.int64)

    def bins(self, times_us, window_us: int) -> list["EventStream"]:
        """Streams of the bins ending at each of ``times_us`` (views; see :meth:`bin_bounds`)."""
        return [self[int(a):int(b)] for a, b in self.bin_bounds(times_us, window_us)]

    def shift_time(self, dt_us: int) -> "EventStream":
        """A copy with ``dt_us`` added to every timestamp."""
        events = self._events.copy()
        events["t"] += np.int64(dt_us)
        return EventStream._wrap(events, self._width, self._height)

    # ------------------------------------------------------------------ simple filters
    def select_polarity(self, polarity: int) -> "EventStream":
        """Events of one polarity (0 = OFF, 1 = ON)."""
        if polarity not in (0, 1):
            raise EventFormatError(f"polarity must be 0 (OFF) or 1 (ON), got {polarity!r}")
        return self[self.p == polarity]

    def crop(self, x0: int, y0: int, width: int, height: int, *, recentre: bool = False) -> "EventStream":
        """Events inside the region of interest ``[x0, x0+width) × [y0, y0+height)``.

        With ``recentre=True`` the coordinates are shifted so the ROI starts at
        (0, 0) and the sensor becomes ``width × height``; otherwise they are kept.
        """
        if width <= 0 or height <= 0 or x0 < 0 or y0 < 0 or x0 + width > self._width or y0 + height > self._height:
            raise EventFormatError(
                f"ROI x0={x0}, y0={y0}, width={width}, height={height} is not inside the "
                f"{self._width}x{self._height} sensor"
            )
        x, y = self.x, self.y
        keep = (x >= x0) & (x < x0 + width) & (y >= y0) & (y < y0 + height)
        events = self._events[keep]
        if not recentre:
            return EventStream._wrap(events, self._width, self._height)
        events = events.copy()
        events["x"] -= np.uint16(x0)
        events["y"] -= np.uint16(y0)
        return EventStream._wrap(events, width, height)

