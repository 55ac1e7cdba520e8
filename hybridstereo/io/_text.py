"""Plain event files: ``t x y p`` text/CSV (E2VID / v2e convention) and ``.npy`` / ``.npz`` arrays.

Text: an optional first line ``width height``, optional ``#`` comments (``# t_offset_us N``
sets the time base: absolute time = t + N µs), then one event a line as ``t x y p``
(whitespace or commas). A header line of column names
(e.g. ``t,x,y,p`` or ``x y t p``) sets the column order. Timestamps with a decimal
point or exponent are seconds, integer ones microseconds (nanoseconds above 10¹⁷);
the unit found is reported as ``Recording.t_unit``. Polarity 0/1 or -1/+1.

``.npy``: a structured array with fields x, y, t, p in any layout — ours (the 16-byte record, or
the packed 13-byte one of hybridstereo ≤ 0.1), dv-processing's ``timestamp``/``polarity``,
faery's ``on`` … (:data:`~hybridstereo.events.FIELD_ALIASES`) — or a 2-D ``[N, 4]`` array with
``columns`` naming its columns.
``.npz``: arrays ``x, y, t, p`` (one camera) or ``<camera>/x`` … (several), with
optional ``width``/``height`` (or ``<camera>/width`` …) and ``t_offset_us``.
"""

from __future__ import annotations

import io
import re
import tokenize
import zipfile
import zlib
from pathlib import Path
from typing import Mapping

import numpy as np

from .._atomic import atomic_output
from ..events import EVENT_DTYPE, FIELD_ALIASES, EventFormatError, EventStream, structured_fields
from ._errors import RecordingError, StorageError, where
from ._recording import ArraySource, Recording, resolve_sensor_size

_NS_THRESHOLD = 10**17
_INT64_MAX = 2**63 - 1
_OFFSET_COMMENT = re.compile(r"#\s*t_offset_us\s*[:=]?\s*([-+]?\d+)\s*$")


class FileRecording(Recording):
    """A recording read whole from a text, ``.npy`` or ``.npz`` file; ``t_unit`` says how t was stored."""

    def __init__(self, *args, t_unit: str, **kwargs):
        super().__init__(*args, **kwargs)
        self.t_unit = t_unit


def _detect_unit(t: np.ndarray, is_float: bool) -> str:
    if is_float:
        return "s"
    if t.size and np.abs(t).max() >= _NS_THRESHOLD:
        return "ns"
    return "us"


def _to_us(t: np.ndarray, unit: str, path) -> np.ndarray:
    """Timestamps in ``unit`` → int64 µs; values that do not fit int64 µs raise (never wrap)."""
    scale = {"s": 1e6, "ms": 1e3, "us": 1.0, "ns": 1e-3}.get(unit)
    if scale is None:
        raise RecordingError(f"{where(path)}t_unit must be 's', 'ms', 'us' or 'ns', got {unit!r}")
    if t.dtype.kind in "iu":
        if unit == "ns":
            t = t // 1000  # in the input dtype: uint64 nanoseconds above 2^63 still fit after the division
        elif unit != "us":
            t = t.astype(np.float64)
    if t.dtype.kind == "u" and t.size and t.max() > _INT64_MAX:
        i = int(np.flatnonzero(t > _INT64_MAX)[0])
        raise RecordingError(f"{where(path)}field 't' has value {t[i]} {unit} at index {i}, beyond the int64 µs range")
    if t.dtype.kind in "iu":
        return t.astype(np.int64)
    f = t.astype(np.float64)
    if not np.isfinite(f).all():
        i = int(np.flatnonzero(~np.isfinite(f))[0])
        raise RecordingError(f"{where(path)}field 't' has non-finite value at index {i}")
    if unit == "us" and not np.all(f == np.round(f)):
        raise RecordingError(f"{where(path)}t_unit='us' but t has fractions; pass t_unit='s'")
    us = np.round(f * scale)
    big = np.abs(us) >= 2.0**63
    if big.any():
        i = int(np.flatnonzero(big)[0])
        raise RecordingError(f"{where(path)}field 't' has value {t[i]} {unit} at index {i}, beyond the int64 µs range")
    return us.astype(np.int64)


def _build_events(x, y, t_us, p, path, camera) -> np.ndarray:
    n = t_us.shape[0]
    for name, v in (("x", x), ("y", y), ("p", p)):
        if v.shape[0] != n:
            raise RecordingError(f"{where(path)}field '{name}' has {v.shape[0]} values but 't' has {n}")
    for name, v in (("x", x), ("y", y)):
        if v.dtype.kind == "f" and not np.all(v == np.round(v)):
            i = int(np.flatnonzero(v != np.round(v))[0])
            raise RecordingError(f"{where(path)}camera '{camera}': field '{name}' has non-integral value {v[i]} at index {i}")
        bad = (v < 0) | (v > 65535)
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise RecordingError(f"{where(path)}camera '{camera}': field '{name}' has value {v[i]} at index {i}, "
                                 "outside [0, 65535]")
    pv = np.asarray(p)
    if pv.dtype == np.bool_:
        pol = pv.astype(np.uint8)
    else:
        bad = (pv != 0) & (pv != 1) & (pv != -1)
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise RecordingError(f"{where(path)}camera '{camera}': field 'p' has value {pv[i]} at index {i}; "
                                 "expected 0/1 or -1/+1")
        pol = (pv > 0).astype(np.uint8)
    events = np.empty(n, dtype=EVENT_DTYPE)
    events["x"], events["y"], events["t"], events["p"] = x, y, t_us, pol
    return events


def _guess(events_list):
    def guess():
        nonempty = [e for e in events_list if e.size]
        if not nonempty:
            return None
        return (max(int(e["x"].max()) for e in nonempty) + 1, max(int(e["y"].max()) for e in nonempty) + 1)
    return guess


# ---------------------------------------------------------------------------------------- text
def _split(line: str) -> list[str]:
    return [tok for tok in re.split(r"[,\s;]+", line.strip()) if tok]


def read_text_recording(path, *, sensor_size=None, t_unit: str | None = None, columns: str | None = None,
                        camera: str = "events") -> FileRecording:
    """Read a ``t x y p`` text/CSV file (see the module notes for the accepted layouts).

    Parameters
    ----------
    t_unit : {"s", "ms", "us", "ns"}, optional
        Unit of t; detected when omitted (decimal point → seconds, else µs).
    columns : str, optional
        Column order as a string such as ``"txyp"`` (default from a header line, else ``"txyp"``).
    """
    path = Path(path)
    try:
        with open(path, "r", encoding="ascii") as fh:
            text = fh.read()
    except (UnicodeDecodeError, OSError) as exc:
        raise RecordingError(f"{where(path)}not a readable text file: {exc}") from None
    stored, order, first_data, t_offset = None, columns, None, 0
    pos, k = 0, 0
    while pos < len(text):  # header lines, up to the first data line (whose offset the parse starts at)
        end = text.find("\n", pos)
        end = len(text) if end < 0 else end
        line = text[pos:end].strip()
        if not line or line.startswith("#") or line.startswith("%"):
            m = _OFFSET_COMMENT.match(line)
            if m:
                t_offset = int(m.group(1))
                if not -_INT64_MAX - 1 <= t_offset <= _INT64_MAX:
                    raise RecordingError(f"{where(path)}line {k + 1}: t_offset_us {t_offset} does not fit int64 µs")
            pos, k = end + 1, k + 1
            continue
        toks = _split(line)
        lowered = [t.lower() for t in toks]
        if all(t in FIELD_ALIASES for t in lowered):
            fields = [FIELD_ALIASES[t] for t in lowered]
            if sorted(fields) != ["p", "t", "x", "y"]:
                raise RecordingError(f"{where(path)}line {k + 1}: header {toks} must name t, x, y and p once each")
            order = order or "".join(fields)
            pos, k = end + 1, k + 1
            continue
        if len(toks) == 2 and stored is None and first_data is None:
            try:
                stored = (int(toks[0]), int(toks[1]))
            except ValueError:
                raise RecordingError(f"{where(path)}line {k + 1}: expected 'width height', found {line[:60]!r}") from None
            pos, k = end + 1, k + 1
            continue
        first_data = pos
        break
    order = order or "txyp"
    if sorted(order) != ["p", "t", "x", "y"]:
        raise RecordingError(f"columns must be a permutation of 'txyp', got {order!r}")
    col, is_float = _parse_rows(text[first_data:] if first_data is not None else "", order, path)
    t_raw, x, y, p = col["t"], col["x"], col["y"], col["p"]
    unit = t_unit or _detect_unit(t_raw, is_float)
    events = _build_events(x, y, _to_us(t_raw, unit, path), p, path, camera)
    width, height = resolve_sensor_size(path, stored, sensor_size, _guess([events]),
                                        stored_from="its 'width height' header")
    src = ArraySource(camera, events, width, height, t_offset_us=t_offset, path=path)
    return FileRecording(path, [src], format="text", t_unit=unit)


def _load_numbers(text: str, dtype, path, usecols=None) -> np.ndarray:
    """``np.loadtxt`` of whitespace-separated numbers (its C parser); errors name the data row."""
    try:
        return np.loadtxt(io.StringIO(text), dtype=dtype, ndmin=2, comments="#", usecols=usecols)
    except ValueError as exc:
        msg = str(exc)
        if "number of columns changed" in msg:
            raise RecordingError(f"{where(path)}rows do not all have the same number of columns: {msg}") from None
        raise RecordingError(f"{where(path)}non-numeric value in a data row: {msg} (rows counted from 0 after the "
                             "header lines)") from None


def _parse_rows(text: str, order: str, path) -> tuple[dict[str, np.ndarray], bool]:
    """The columns of the data lines as numbers: ``{"t", "x", "y", "p": ndarray}`` and whether t is fractional.

    ``text`` holds the data lines (from the first one on). All-integer files (the common case: µs or ns)
    are parsed once as int64, exactly; when some value is
    not an integer, t is parsed as int64 if it can be (else float64: seconds, as a decimal point or an
    exponent says) and x, y, p as float64 (integral values are checked later).
    """
    for sep in ",;":  # separators as spaces; '%' comments as '#' (one comment mark keeps NumPy in C)
        if sep in text:
            text = text.replace(sep, " ")
    if "%" in text:
        text = text.replace("%", "#")
    if not text.strip():
        return {c: np.empty(0, np.int64) for c in "txyp"}, False
    try:
        table = np.loadtxt(io.StringIO(text), dtype=np.int64, ndmin=2, comments="#")
        is_float = False
    except ValueError:
        table = _load_numbers(text, np.float64, path)
        is_float = None
    if table.shape[1] != 4:
        raise RecordingError(f"{where(path)}expected 4 columns (t x y p), found {table.shape[1]}")
    col = {c: table[:, i] for i, c in enumerate(order)}
    if is_float is None:  # some value is no integer: is it t (seconds) or another column?
        try:
            col["t"] = np.loadtxt(io.StringIO(text), dtype=np.int64, ndmin=1, comments="#", usecols=order.index("t"))
            is_float = False
        except ValueError:
            is_float = True
    return col, is_float


def write_text(path, stream: EventStream, *, t_unit: str = "us", header: bool = True, delimiter: str = " ",
               t_offset_us: int = 0, overwrite: bool = False) -> None:
    """Write ``t x y p`` lines (``width height`` first when ``header``); ``t_unit`` "us" or "s" (exact decimals).

    A non-zero ``t_offset_us`` (µs, absolute time of t = 0) is kept as a ``# t_offset_us N`` line,
    which the reader applies. The file is written under a temporary name and renamed into place;
    an existing ``path`` is replaced only with ``overwrite=True``.
    """
    if not isinstance(stream, EventStream):
        raise RecordingError(f"{where(path)}stream must be an EventStream, got {type(stream).__name__}")
    if t_unit not in ("us", "s"):
        raise RecordingError(f"t_unit must be 'us' or 's', got {t_unit!r}")
    if delimiter not in (" ", ",", "\t"):
        raise RecordingError(f"delimiter must be ' ', ',' or a tab, got {delimiter!r}")
    t_offset_us = _check_offset(t_offset_us, path)
    t = stream.t
    if t_unit == "s":
        sign = np.where(t < 0, "-", "")
        a = np.abs(t)
        t_col = np.char.add(np.char.add(sign, (a // 1_000_000).astype(str)),
                            np.char.add(".", np.char.zfill((a % 1_000_000).astype(str), 6)))
    else:
        t_col = t.astype(str)
    d = delimiter
    lines = np.char.add(np.char.add(np.char.add(t_col, d + ""), np.char.add(stream.x.astype(str), d)),
                        np.char.add(np.char.add(stream.y.astype(str), d), stream.p.astype(str)))
    with atomic_output(path, overwrite=overwrite, error=RecordingError, storage=StorageError) as tmp, \
            open(tmp, "w", encoding="ascii") as fh:
        if header:
            fh.write(f"{stream.width}{d}{stream.height}\n")
        if t_offset_us:
            fh.write(f"# t_offset_us {t_offset_us}\n")
        if lines.size:
            fh.write("\n".join(lines.tolist()))
            fh.write("\n")


# ---------------------------------------------------------------------------------------- npy / npz
def _fields_of(arr: np.ndarray, path, columns: str | None):
    if arr.dtype.names:  # any layout, ours (old packed or aligned) or another library's field names
        try:
            return structured_fields(arr, str(path))
        except EventFormatError as exc:
            raise RecordingError(str(exc)) from None
    if arr.ndim == 2 and arr.shape[1] == 4:
        order = columns or "txyp"
        if sorted(order) != ["p", "t", "x", "y"]:
            raise RecordingError(f"columns must be a permutation of 'txyp', got {order!r}")
        return {c: arr[:, i] for i, c in enumerate(order)}
    raise RecordingError(
        f"{where(path)}expected a structured array (x, y, t, p) or an [N, 4] array, found {arr.dtype} {arr.shape}"
    )


def _camera_events(fields, path, camera, t_unit):
    t = np.asarray(fields["t"])
    if t.ndim != 1 or t.dtype.kind not in "iuf":
        raise RecordingError(f"{where(path)}camera '{camera}': field 't' must be 1-D numbers, found {t.dtype} {t.shape}")
    unit = t_unit or _detect_unit(t, t.dtype.kind == "f")
    x, y, p = (np.asarray(fields[k]) for k in "xyp")
    for k, v in (("x", x), ("y", y), ("p", p)):
        if v.dtype.kind not in "iufb" or v.ndim != 1:
            raise RecordingError(f"{where(path)}camera '{camera}': field '{k}' must be 1-D numbers, found {v.dtype}")
    return _build_events(x, y, _to_us(t, unit, path), p, path, camera), unit


#: Largest uncompressed/compressed size ratio of a zip member by method: stored 1, deflate's format
#: limit 1032:1; bzip2 and LZMA (never written by NumPy) get a generous 2^16.
_ZIP_RATIO = {zipfile.ZIP_STORED: 1, zipfile.ZIP_DEFLATED: 1032}
_DEFAULT_ZIP_RATIO = 1 << 16


def _check_npy_header(fh, available: int, path, name: str) -> None:
    """Raise unless the ``.npy`` header at ``fh`` declares at most the ``available`` bytes that follow it."""
    version = np.lib.format.read_magic(fh)
    # a 3.0 header differs from 2.0 only in its text encoding, which does not change shape or itemsize
    reader = np.lib.format.read_array_header_1_0 if version == (1, 0) else np.lib.format.read_array_header_2_0
    shape, _, dtype = reader(fh)
    if dtype.hasobject:
        return  # a pickle of any size (loading it needs allow_pickle=True, refused unless asked for)
    declared = int(np.prod(shape, dtype=object)) * dtype.itemsize
    if declared > available - fh.tell():
        raise RecordingError(
            f"{where(path)}{name}declares an array of shape {shape} and dtype {dtype} ({declared} bytes) but only "
            f"{available} bytes are stored; the file is truncated or corrupted"
        )


def check_declared_sizes(fh, path) -> None:
    """Check the declared array sizes of a ``.npy``/``.npz`` (binary file ``fh``) against its stored bytes,
    before numpy allocates them; ``fh`` is left at its start."""
    try:
        _check_declared_sizes(fh, path)
    finally:
        fh.seek(0)


def _check_declared_sizes(fh, path) -> None:
    head = fh.read(6)
    fh.seek(0)
    if head == b"\x93NUMPY":
        _check_npy_header(fh, Path(path).stat().st_size, path, "")
        return
    if not head.startswith(b"PK"):
        return  # numpy itself reports what the file is not
    with zipfile.ZipFile(fh) as z:
        for info in z.infolist():
            most = info.compress_size * _ZIP_RATIO.get(info.compress_type, _DEFAULT_ZIP_RATIO)
            if info.file_size > most:
                raise RecordingError(
                    f"{where(path)}member {info.filename!r} declares {info.file_size} bytes from {info.compress_size} "
                    "compressed ones, more than its compression allows; the file is corrupted"
                )
            if info.filename.endswith(".npy"):
                with z.open(info) as member:
                    if member.read(6) == b"\x93NUMPY":
                        member.seek(0)
                        _check_npy_header(member, info.file_size, path, f"member {info.filename!r} ")


def _npz_int(data, key: str, path, lo: int, hi: int) -> int:
    """The one-integer array ``data[key]`` as an int in ``[lo, hi]``; other types, sizes or values raise."""
    v = np.asarray(data[key])
    if v.dtype.kind not in "iu" or v.size != 1:
        raise RecordingError(f"{where(path)}array {key!r} must hold one integer, found {v.dtype} {v.shape} "
                             f"{v.reshape(-1)[:3].tolist()}")
    value = int(v.reshape(-1)[0])
    if not lo <= value <= hi:
        raise RecordingError(f"{where(path)}array {key!r} = {value} is outside [{lo}, {hi}]")
    return value


def read_npy_recording(path, *, sensor_size=None, t_unit: str | None = None, columns: str | None = None,
                       camera: str = "events") -> FileRecording:
    """Read a ``.npy`` (one camera) or ``.npz`` (one or several cameras); never unpickles."""
    path = Path(path)
    # numpy leaks its own file handle when a damaged zip fails to open, so we own the handle
    try:
        with open(path, "rb") as fh:
            check_declared_sizes(fh, path)
            loaded = np.load(fh, allow_pickle=False)
            if isinstance(loaded, np.lib.npyio.NpzFile):
                with loaded as z:
                    loaded = {k: z[k] for k in z.files}
    except RecordingError:
        raise
    except (ValueError, OSError, EOFError, KeyError, SyntaxError, NotImplementedError, RuntimeError, zipfile.BadZipFile,
            zlib.error, tokenize.TokenError) as exc:
        # numpy parses .npy headers in Python (ValueError, SyntaxError, TokenError, EOFError); zipfile raises
        # NotImplementedError for an unknown compression method and RuntimeError for an encrypted member
        raise RecordingError(f"{where(path)}not a readable .npy/.npz file (truncated or corrupted?): {exc}") from None
    if isinstance(loaded, np.ndarray):
        events, unit = _camera_events(_fields_of(loaded, path, columns), path, camera, t_unit)
        size = resolve_sensor_size(path, None, sensor_size, _guess([events]))
        return FileRecording(path, [ArraySource(camera, events, *size, path=path)], format="npy", t_unit=unit)
    data = loaded
    cams = []
    if all(k in data for k in "xytp"):
        cams.append(("", camera))
    prefixed = sorted({k.split("/", 1)[0] for k in data if "/" in k})
    for c in prefixed:
        if all(f"{c}/{k}" in data for k in "xytp"):
            cams.append((f"{c}/", c))
    if not cams:
        raise RecordingError(f"{where(path)}.npz needs arrays x, y, t, p or <camera>/x ...; it has {sorted(data)}")
    order = data.get("cameras")
    if order is not None:
        names = [str(n) for n in np.atleast_1d(order)]
        cams.sort(key=lambda c: names.index(c[1]) if c[1] in names else len(names))
    t_off = _npz_int(data, "t_offset_us", path, -_INT64_MAX - 1, _INT64_MAX) if "t_offset_us" in data else 0
    sources, units, all_events = [], set(), []
    for prefix, name in cams:
        events, unit = _camera_events({k: data[prefix + k] for k in "xytp"}, path, name, t_unit)
        units.add(unit)
        all_events.append((prefix, name, events))
    for prefix, name, events in all_events:
        stored = None
        if prefix + "width" in data and prefix + "height" in data:
            stored = (_npz_int(data, prefix + "width", path, 1, 65535), _npz_int(data, prefix + "height", path, 1, 65535))
        size = resolve_sensor_size(path, stored, sensor_size, _guess([e for _, _, e in all_events]),
                                   stored_from="its width/height arrays")
        sources.append(ArraySource(name, events, *size, t_offset_us=t_off, path=path))
    return FileRecording(path, sources, format="npz", t_unit="/".join(sorted(units)))


def _check_offset(t_offset_us, path) -> int:
    if isinstance(t_offset_us, bool) or not isinstance(t_offset_us, (int, np.integer)) \
            or not -_INT64_MAX - 1 <= int(t_offset_us) <= _INT64_MAX:
        raise RecordingError(f"{where(path)}t_offset_us must be an int64 integer (µs), got {t_offset_us!r}")
    return int(t_offset_us)


def write_npz(path, streams: Mapping[str, EventStream] | EventStream, *, t_offset_us: int = 0,
              compressed: bool = True, overwrite: bool = False) -> None:
    """Write streams to ``.npz``: ``<camera>/x, y, t, p, width, height`` plus ``cameras`` and ``t_offset_us``.

    Written under a temporary name and renamed into place; an existing ``path`` is replaced only
    with ``overwrite=True``.
    """
    if isinstance(streams, EventStream):
        streams = {"events": streams}
    if not isinstance(streams, Mapping) or not streams or not all(isinstance(s, EventStream) for s in streams.values()):
        raise RecordingError("streams must be an EventStream or a non-empty mapping of camera -> EventStream")
    arrays = {"cameras": np.array(list(streams)), "t_offset_us": np.int64(_check_offset(t_offset_us, path))}
    for cam, s in streams.items():
        if "/" in cam:
            raise RecordingError(f"camera name {cam!r} must not contain '/'")
        arrays.update({f"{cam}/x": s.x, f"{cam}/y": s.y, f"{cam}/t": s.t, f"{cam}/p": s.p,
                       f"{cam}/width": np.int64(s.width), f"{cam}/height": np.int64(s.height)})
    with atomic_output(path, overwrite=overwrite, error=RecordingError, storage=StorageError) as tmp, \
            open(tmp, "wb") as fh:
        (np.savez_compressed if compressed else np.savez)(fh, **arrays)
