"""DSEC-layout HDF5 events (read lazily through ``ms_to_idx``, written in chunks) and MVSEC arrays.

DSEC layout (https://dsec.ifi.uzh.ch/data-format/)::

    /events/x  uint16 [N]     column
    /events/y  uint16 [N]     row
    /events/t  uint32 [N]     µs relative to /t_offset
    /events/p  uint8  [N]     0 OFF, 1 ON
    /ms_to_idx uint64 [M]     ms_to_idx[m] = first index with t >= m·1000
    /t_offset  int64  scalar  absolute µs of t = 0

MVSEC layout: ``/davis/<camera>/events`` float64 ``[N, 4]`` = (x, y, t seconds, p ±1),
optional ``/davis/<camera>/image_raw`` ``[K, H, W]`` uint8 with ``image_raw_ts`` (seconds).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from .._atomic import GuardedFile, PendingOutput
from ..events import EVENT_DTYPE, EventStream
from ._errors import RecordingError, StorageError, where
from ._recording import (CameraSource, Recording, check_sensor_size, check_time_base, resolve_sensor_size,
                         validate_events, validate_fields)

_UINT32_SPAN = 2**32
#: Events per HDF5 chunk of the writer: small enough that a 50 ms window decompresses little.
DEFAULT_CHUNK_EVENTS = 1 << 16
COMPRESSIONS = (None, "blosc", "zstd", "gzip", "lzf")
#: Largest decompressed/stored size ratio of one HDF5 filter (by filter id): deflate's format limit is
#: 1032:1, LZF's about 88:1 (measured on zeros); zstd and Blosc (zstd inside) reach ~32 000:1 on
#: zeros, so they and any unknown filter get 2^16.
_FILTER_RATIO = {1: 1032, 32000: 128}
_DEFAULT_FILTER_RATIO = 1 << 16
#: Declared sizes up to this many bytes pass unchecked: reading them is harmless even when HDF5 fills
#: unwritten chunks with the fill value (which a writer may rely on).
_UNCHECKED_BYTES = 1 << 26


def _h5py():
    import h5py
    import hdf5plugin  # noqa: F401  (registers Blosc/zstd filters so DSEC files open)

    return h5py


def check_hdf5_header(path) -> None:
    """Raise :class:`RecordingError` unless ``path`` is a regular file that HDF5 itself recognises
    (``h5py.is_hdf5``: the superblock signature at offset 0 or after a user block)."""
    p = Path(path)
    if not p.is_file():
        raise RecordingError(f"{where(path)}no such file")
    if not _h5py().is_hdf5(str(p)):
        raise RecordingError(f"{where(path)}not an HDF5 file (no HDF5 superblock; {p.stat().st_size} bytes)")


def open_h5_file(path):
    """Open an HDF5 file read-only after checking its header; errors become :class:`RecordingError`."""
    check_hdf5_header(path)
    h5py = _h5py()
    try:
        return h5py.File(path, "r")
    except (OSError, ValueError) as exc:
        raise RecordingError(f"{where(path)}HDF5 library cannot open the file (truncated or corrupted?): {exc}") from None


def _h5_guard(path, fn, *args):
    """Run ``fn`` turning HDF5 library errors on damaged metadata into :class:`RecordingError`."""
    try:
        return fn(*args)
    except RecordingError:
        raise
    except (OSError, RuntimeError, KeyError, TypeError, ValueError, IndexError) as exc:
        raise RecordingError(f"{where(path)}damaged HDF5 structure (truncated or corrupted?): {exc}") from None


def _compression_kwargs(compression):
    if compression not in COMPRESSIONS:
        raise RecordingError(f"compression must be one of {COMPRESSIONS}, got {compression!r}")
    if compression is None:
        return {}
    if compression in ("gzip", "lzf"):
        return {"compression": compression}
    import hdf5plugin

    if compression == "zstd":
        return dict(hdf5plugin.Zstd(clevel=3))
    return dict(hdf5plugin.Blosc(cname="zstd", clevel=3, shuffle=hdf5plugin.Blosc.SHUFFLE))


def check_declared_size(dataset, path) -> None:
    """Raise :class:`RecordingError` when ``dataset`` declares more bytes than the file can hold.

    The bound is the bytes stored for the dataset (at most the file size) times the
    largest expansion ratio of its filters (1 without filters), or 64 MiB when that is more,
    so a damaged shape cannot make a reader allocate gigabytes from a small file.
    """
    declared = int(np.prod(dataset.shape, dtype=object)) * dataset.dtype.itemsize
    stored = min(int(dataset.id.get_storage_size()), os.path.getsize(path))
    plist = dataset.id.get_create_plist()
    ratio = 1
    for k in range(plist.get_nfilters()):
        ratio *= _FILTER_RATIO.get(plist.get_filter(k)[0], _DEFAULT_FILTER_RATIO)
    if declared > max(stored * ratio, _UNCHECKED_BYTES):
        raise RecordingError(
            f"{where(path)}{dataset.name} declares shape {dataset.shape} ({declared} bytes) but the file stores "
            f"{stored} bytes for it (at most {stored * ratio} bytes decompressed); the file is truncated or corrupted"
        )


def _int_field(values: np.ndarray, field: str, lo: int, hi: int, path, camera, index_offset: int) -> np.ndarray:
    """Check that integer-valued ``values`` lie in ``[lo, hi]`` before a narrowing cast."""
    if values.dtype.kind not in "iub":
        if values.dtype.kind == "f":
            bad = ~np.isfinite(values) | (values != np.round(values))
            if bad.any():
                i = int(np.flatnonzero(bad)[0])
                raise RecordingError(
                    f"{where(path)}camera '{camera}': field '{field}' has non-integral value {values[i]!r} "
                    f"at index {index_offset + i}"
                )
        else:
            raise RecordingError(f"{where(path)}camera '{camera}': field '{field}' has dtype {values.dtype}")
    if values.size and (values.min() < lo or values.max() > hi):
        i = int(np.flatnonzero((values < lo) | (values > hi))[0])
        raise RecordingError(
            f"{where(path)}camera '{camera}': field '{field}' has value {values[i]} at index {index_offset + i}, "
            f"outside [{lo}, {hi}]"
        )
    return values


class DsecH5Source(CameraSource):
    """One DSEC ``events.h5`` file, read window by window through ``ms_to_idx``."""

    def __init__(self, path, name: str, *, sensor_size=None, stored_size=None, stored_from: str = "the file"):
        self.path = path
        self.name = name
        self._file = open_h5_file(path)
        try:
            _h5_guard(path, self._init_structure)
            if stored_size is None:
                attr_size = _h5_guard(path, self._attr_size)
                if attr_size is not None:
                    stored_size, stored_from = attr_size, "its width/height attributes"
            self.width, self.height = resolve_sensor_size(path, stored_size, sensor_size, self._guess_size,
                                                          stored_from=stored_from)
        except BaseException:
            self._file.close()
            raise

    # ------------------------------------------------------------------ structure
    def _attr_size(self):
        attrs = self._file.attrs
        if "width" in attrs and "height" in attrs:
            return (int(np.asarray(attrs["width"]).reshape(-1)[0]), int(np.asarray(attrs["height"]).reshape(-1)[0]))
        return None

    def _init_structure(self) -> None:
        f, path = self._file, self.path
        if "events" not in f or not hasattr(f["events"], "keys"):
            raise RecordingError(f"{where(path)}missing group /events (not a DSEC events file)")
        ds = {}
        for k in ("x", "y", "t", "p"):
            if k not in f["events"]:
                raise RecordingError(f"{where(path)}missing dataset /events/{k}")
            d = f["events"][k]
            if not hasattr(d, "shape") or len(d.shape) != 1:
                raise RecordingError(f"{where(path)}/events/{k} must be a 1-D dataset, found {getattr(d, 'shape', d)}")
            if d.dtype.kind not in "iub":
                raise RecordingError(f"{where(path)}/events/{k} has dtype {d.dtype}, expected integers")
            ds[k] = d
        n = ds["x"].shape[0]
        for k, d in ds.items():
            if d.shape[0] != n:
                raise RecordingError(f"{where(path)}/events/{k} has {d.shape[0]} values but /events/x has {n}")
            check_declared_size(d, path)
        self._ds, self._n = ds, n
        self._t_first = self._t_last = None
        if n:
            self._t_first, self._t_last = int(self._read(ds["t"], 0)), int(self._read(ds["t"], n - 1))
            if self._t_first < 0:
                raise RecordingError(f"{where(path)}/events/t[0] = {self._t_first} is negative; DSEC stores "
                                     "t ≥ 0 relative to /t_offset")
        self.t_offset_us = 0
        if "t_offset" in f:
            d = f["t_offset"]
            if not hasattr(d, "shape") or d.size != 1 or d.dtype.kind not in "iu":
                raise RecordingError(f"{where(path)}/t_offset must be one integer (µs), found {d}")
            self.t_offset_us = int(np.asarray(d[()]).reshape(-1)[0])
        if n:
            check_time_base(path, self.name, self.t_offset_us, self._t_first, self._t_last, "/t_offset")
        self._ms = None
        if "ms_to_idx" in f:
            d = f["ms_to_idx"]
            if not hasattr(d, "shape") or len(d.shape) != 1 or d.dtype.kind not in "iu" or d.shape[0] == 0:
                raise RecordingError(f"{where(path)}/ms_to_idx must be a non-empty 1-D integer dataset, found {d}")
            most = (self._t_last // 1000 if n else 0) + 2
            if d.shape[0] > most:
                raise RecordingError(
                    f"{where(path)}/ms_to_idx declares {d.shape[0]} entries but the last event (t = {self._t_last} µs) "
                    f"needs at most {most}; the index is corrupted"
                )
            check_declared_size(d, path)
            ms = self._read(d, slice(None)).astype(np.int64)
            bad = np.flatnonzero((ms < 0) | (ms > n))
            if bad.size:
                raise RecordingError(
                    f"{where(path)}/ms_to_idx[{bad[0]}] = {ms[bad[0]]} is outside [0, {n}] (number of events)"
                )
            if ms.size > 1 and (np.diff(ms) < 0).any():
                i = int(np.flatnonzero(np.diff(ms) < 0)[0]) + 1
                raise RecordingError(f"{where(path)}/ms_to_idx decreases at index {i}; the index is corrupted")
            if ms[0] != 0:
                raise RecordingError(f"{where(path)}/ms_to_idx[0] = {ms[0]}, expected 0")
            self._ms = ms

    def _read(self, dataset, sel):
        try:
            return dataset[sel]
        except (OSError, ValueError, RuntimeError) as exc:
            raise RecordingError(
                f"{where(self.path)}reading {dataset.name} failed (truncated or corrupted data?): {exc}"
            ) from None

    def _guess_size(self):
        if self._n == 0:
            return None
        mx = my = 0
        step = 1 << 22
        for a in range(0, self._n, step):
            mx = max(mx, int(self._read(self._ds["x"], slice(a, a + step)).max()))
            my = max(my, int(self._read(self._ds["y"], slice(a, a + step)).max()))
        return (mx + 1, my + 1)

    def __len__(self) -> int:
        return self._n

    # ------------------------------------------------------------------ reading
    def _search_t(self, value: int) -> int:
        """First index with t >= value (binary search on the dataset; used without ms_to_idx)."""
        lo, hi = 0, self._n
        t = self._ds["t"]
        while lo < hi:
            mid = (lo + hi) // 2
            if int(self._read(t, mid)) < value:
                lo = mid + 1
            else:
                hi = mid
        return lo

    def _bounds(self, start: int, end: int) -> tuple[int, int]:
        """Index range guaranteed to contain all events with start <= t < end."""
        if self._ms is None:
            return self._search_t(start), self._search_t(end)
        ms, last = self._ms, self._ms.size - 1
        m0 = start // 1000
        a = int(ms[m0]) if m0 <= last else self._n
        m1 = -(-end // 1000)
        b = int(ms[m1]) if m1 <= last else self._n
        return a, max(a, b)

    def read(self, start, end):
        n = self._n
        if n == 0:
            return np.empty(0, dtype=EVENT_DTYPE)
        start = 0 if start is None else max(int(start), 0)  # no event has t < 0 (checked when opened)
        end = self._t_last + 1 if end is None else min(int(end), self._t_last + 1)
        if end <= start:
            return np.empty(0, dtype=EVENT_DTYPE)
        a, b = self._bounds(start, end)
        lo, hi = max(a - 1, 0), min(b + 1, n)
        t_block = self._read(self._ds["t"], slice(lo, hi)).astype(np.int64)
        if self._ms is not None:
            self._check_index(t_block, lo, a, b, start, end)
        i0 = a + int(np.searchsorted(t_block[a - lo:b - lo], start, side="left"))
        i1 = a + int(np.searchsorted(t_block[a - lo:b - lo], end, side="left"))
        sel = slice(i0, i1)
        fields = {}
        for k in ("x", "y", "p"):
            v = self._read(self._ds[k], sel)
            if v.dtype != (np.uint8 if k == "p" else np.uint16):
                v = _int_field(v, k, 0, 1 if k == "p" else 65535, self.path, self.name, i0)
            fields[k] = v
        t = t_block[i0 - lo:i1 - lo]
        if t.size and t.min() < 0:
            i = int(np.flatnonzero(t < 0)[0])
            raise RecordingError(f"{where(self.path)}camera '{self.name}': negative t = {t[i]} at index {i0 + i}")
        validate_fields(fields["x"], fields["y"], t, fields["p"], self.width, self.height, self.path, self.name,
                        index_offset=i0)
        events = np.empty(i1 - i0, dtype=EVENT_DTYPE)
        events["x"], events["y"], events["t"], events["p"] = fields["x"], fields["y"], t, fields["p"]
        return events

    def _check_index(self, t_block, lo, a, b, start, end) -> None:
        m0, m1 = start // 1000, -(-end // 1000)
        if a < b and t_block[a - lo] < m0 * 1000 and m0 < self._ms.size:
            raise RecordingError(
                f"{where(self.path)}/ms_to_idx[{m0}] = {a} but t[{a}] = {t_block[a - lo]} < {m0 * 1000}; "
                "ms_to_idx disagrees with /events/t"
            )
        if a > 0 and a - 1 >= lo and m0 < self._ms.size and t_block[a - 1 - lo] >= m0 * 1000:
            raise RecordingError(
                f"{where(self.path)}/ms_to_idx[{m0}] = {a} but t[{a - 1}] = {t_block[a - 1 - lo]} >= {m0 * 1000}; "
                "ms_to_idx disagrees with /events/t"
            )
        if b < self._n and m1 < self._ms.size and b - lo < t_block.size and t_block[b - lo] < m1 * 1000:
            raise RecordingError(
                f"{where(self.path)}/ms_to_idx[{m1}] = {b} but t[{b}] = {t_block[b - lo]} < {m1 * 1000}; "
                "ms_to_idx disagrees with /events/t"
            )

    def time_range(self):
        return None if self._n == 0 else (self._t_first, self._t_last + 1)

    def close(self) -> None:
        if self._file.id.valid:
            self._file.close()


def _camera_name_from_path(path: Path) -> str:
    parent = path.resolve().parent.name
    return parent if parent in ("left", "right") else "events"


def is_mvsec(f) -> bool:
    return "davis" in f and hasattr(f["davis"], "keys") and any(
        hasattr(f["davis"][c], "keys") and "events" in f["davis"][c] for c in f["davis"].keys()
    )


class MvsecSource(CameraSource):
    """``/davis/<camera>/events`` of an MVSEC file: float64 [N, 4] = (x, y, t_s, p ±1)."""

    def __init__(self, file, path, name: str, *, sensor_size=None, stored_size=None):
        self.path, self.name, self._file = path, name, file
        group = file["davis"][name]
        d = group["events"]
        if not hasattr(d, "shape") or len(d.shape) != 2 or d.shape[1] != 4:
            raise RecordingError(
                f"{where(path)}/davis/{name}/events must have shape [N, 4] (x, y, t_s, p), found {getattr(d, 'shape', d)}"
            )
        if d.dtype.kind not in "fiu":
            raise RecordingError(f"{where(path)}/davis/{name}/events has dtype {d.dtype}, expected numbers")
        check_declared_size(d, path)
        self._ds = d
        t_s = self._read(d, (slice(None), 2)).astype(np.float64)
        if not np.isfinite(t_s).all():
            i = int(np.flatnonzero(~np.isfinite(t_s))[0])
            raise RecordingError(f"{where(path)}/davis/{name}/events: non-finite t at row {i}")
        self._t_us = np.round(t_s * 1e6).astype(np.int64)
        if self._t_us.size > 1 and (np.diff(self._t_us) < 0).any():
            i = int(np.flatnonzero(np.diff(self._t_us) < 0)[0]) + 1
            raise RecordingError(
                f"{where(path)}camera '{name}': field 't' decreases at index {i} "
                f"({self._t_us[i - 1]} -> {self._t_us[i]} µs)"
            )
        self.t_offset_us = 0
        stored = stored_size
        self._images = None
        if "image_raw" in group and "image_raw_ts" in group:
            img = group["image_raw"]
            if len(img.shape) != 3 or img.shape[0] != group["image_raw_ts"].shape[0]:
                raise RecordingError(
                    f"{where(path)}/davis/{name}/image_raw must be [K, H, W] with K = len(image_raw_ts), "
                    f"found {img.shape} and {group['image_raw_ts'].shape}"
                )
            for k in ("image_raw", "image_raw_ts"):
                check_declared_size(group[k], path)
            stored = (int(img.shape[2]), int(img.shape[1]))
            self._images = (img, group["image_raw_ts"])
        self.width, self.height = resolve_sensor_size(path, stored, sensor_size, self._guess_size,
                                                      stored_from="its image_raw frames")

    def _read(self, dataset, sel):
        try:
            return dataset[sel]
        except (OSError, ValueError, RuntimeError) as exc:
            raise RecordingError(f"{where(self.path)}reading {dataset.name} failed: {exc}") from None

    def _guess_size(self):
        if self._t_us.size == 0:
            return None
        ev = self._read(self._ds, slice(None))
        return (int(ev[:, 0].max()) + 1, int(ev[:, 1].max()) + 1)

    def first_time_us(self) -> int | None:
        return int(self._t_us[0]) if self._t_us.size else None

    def time_range(self):
        return None if self._t_us.size == 0 else (int(self._t_us[0]), int(self._t_us[-1]) + 1)

    def read(self, start, end):
        t = self._t_us
        i0 = 0 if start is None else int(np.searchsorted(t, start, side="left"))
        i1 = t.size if end is None else int(np.searchsorted(t, end, side="left"))
        i1 = max(i0, i1)
        rows = self._read(self._ds, slice(i0, i1))
        events = np.empty(i1 - i0, dtype=EVENT_DTYPE)
        events["x"] = _int_field(rows[:, 0], "x", 0, 65535, self.path, self.name, i0)
        events["y"] = _int_field(rows[:, 1], "y", 0, 65535, self.path, self.name, i0)
        p = rows[:, 3]
        bad = (p != 1) & (p != -1) & (p != 0)
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise RecordingError(
                f"{where(self.path)}camera '{self.name}': field 'p' has value {p[i]} at index {i0 + i}; MVSEC uses ±1"
            )
        events["p"] = p > 0
        events["t"] = t[i0:i1]
        validate_events(events, self.width, self.height, self.path, self.name, index_offset=i0)
        return events

    def frames(self):
        if self._images is None:
            return []
        img, ts = self._images
        times = np.round(self._read(ts, slice(None)).astype(np.float64) * 1e6).astype(np.int64)
        return [(int(times[k]), np.asarray(self._read(img, k), dtype=np.uint8)) for k in range(times.size)]


def read_h5_recording(path, *, sensor_size=None) -> Recording:
    """Open a DSEC ``events.h5`` (one camera) or an MVSEC ``.hdf5`` (cameras under ``/davis``)."""
    path = Path(path)
    f = open_h5_file(path)
    try:
        return _h5_guard(path, _read_h5_recording, f, path, sensor_size)
    except BaseException:
        if f.id.valid:
            f.close()
        raise


def _sidecar_size(path: Path):
    """Sensor size from the sequence folder around ``<seq>/events/<camera>/events.h5`` (meta.json or calibration)."""
    folder = path.resolve().parent
    if folder.parent.name != "events":
        return None, None
    seq = folder.parent.parent
    meta = seq / "meta.json"
    if meta.is_file():
        import json

        try:
            data = json.loads(meta.read_text())
            return (int(data["width"]), int(data["height"])), str(meta)
        except (ValueError, KeyError, TypeError):
            pass
    calib = seq / "calibration" / "cam_to_cam.yaml"
    if calib.is_file():
        import yaml

        try:
            res = yaml.safe_load(calib.read_text())["intrinsics"]["cam0"]["resolution"]
            return (int(res[0]), int(res[1])), str(calib)
        except (yaml.YAMLError, KeyError, TypeError, IndexError, ValueError):
            pass
    return None, None


def _read_h5_recording(f, path, sensor_size):
    if "events" in f:
        f.close()
        stored, stored_from = _sidecar_size(path)
        src = DsecH5Source(path, _camera_name_from_path(path), sensor_size=sensor_size, stored_size=stored,
                           stored_from=stored_from or "the file")
        return Recording(path, [src], format="dsec-h5")
    if is_mvsec(f):
        names = [c for c in f["davis"].keys() if hasattr(f["davis"][c], "keys") and "events" in f["davis"][c]]
        order = sorted(names, key=lambda c: (c != "left", c != "right", c))
        shapes = [f["davis"][c]["image_raw"].shape for c in order if "image_raw" in f["davis"][c]]
        stored = (int(shapes[0][2]), int(shapes[0][1])) if shapes and len(shapes[0]) == 3 else None
        sources = [MvsecSource(f, path, c, sensor_size=sensor_size, stored_size=stored) for c in order]
        firsts = [s.first_time_us() for s in sources if s.first_time_us() is not None]
        return _MvsecRecording(f, path, sources, t_offset_us=min(firsts) if firsts else 0, format="mvsec-h5")
    found = sorted(f.keys())
    f.close()
    raise RecordingError(
        f"{where(path)}HDF5 file has neither DSEC /events/{{x,y,t,p}} nor MVSEC /davis/<camera>/events; "
        f"top-level entries: {found}"
    )


class _MvsecRecording(Recording):
    def __init__(self, file, *args, **kwargs):
        self._file = file
        super().__init__(*args, **kwargs)

    def close(self) -> None:
        if self._file.id.valid:
            self._file.close()


class H5EventWriter:
    """Write one camera's events to a DSEC-layout HDF5 file in time-ordered chunks.

    Memory stays bounded by one chunk: datasets grow as chunks arrive and
    ``ms_to_idx`` is extended incrementally. The file is written under a temporary
    name beside ``path`` and renamed onto it by :meth:`close`; when used as a context
    manager, an exception removes the temporary file. A full disk raises
    :class:`RecordingError` (the temporary removed), never a crash.

    Parameters
    ----------
    path : path-like
        Output ``.h5`` file; an existing one is replaced only with ``overwrite=True``.
    width, height : int, optional
        Sensor size, stored as root attributes ``width``/``height`` (DSEC itself has
        none); taken from the first stream when omitted.
    t_offset_us : int, optional
        Absolute µs of t = 0, written to ``/t_offset``; stored t = stream t − t_offset_us
        must fit uint32 (71 minutes). Default: 0 when the first chunk fits, else the
        first event's t.
    compression : {"blosc", "zstd", "gzip", "lzf", None}
        ``"blosc"`` is Blosc with zstd and byte shuffle as in DSEC releases; ``"zstd"``
        the plain zstd filter. Both need ``hdf5plugin`` to read.
    chunk_events : int
        HDF5 chunk length in events.
    overwrite : bool
        Replace an existing ``path``.
    """

    def __init__(self, path, *, width: int | None = None, height: int | None = None,
                 t_offset_us: int | None = None, compression: str | None = "blosc",
                 chunk_events: int = DEFAULT_CHUNK_EVENTS, overwrite: bool = False):
        self._filters = _compression_kwargs(compression)
        if not isinstance(chunk_events, (int, np.integer)) or chunk_events <= 0:
            raise RecordingError(f"chunk_events must be a positive integer, got {chunk_events!r}")
        self._size = None if width is None and height is None else check_sensor_size((width, height), path)
        self._out = PendingOutput(path, overwrite=overwrite, error=RecordingError, storage=StorageError)
        self.path = self._out.target
        self._t_offset = None if t_offset_us is None else int(t_offset_us)
        self._chunk = int(chunk_events)
        self._n = 0
        self._next_ms = 0
        self._last_t = None
        h5py = _h5py()
        try:
            self._raw = GuardedFile(self._out.tmp)
        except OSError as exc:
            raise self._out.failed(exc) from exc
        try:
            self._f = h5py.File(self._raw, "w")
        except BaseException:
            self._raw.close()
            self._out.discard()
            raise
        self._closed = False
        self._ds = {}
        for k, dt in (("x", np.uint16), ("y", np.uint16), ("t", np.uint32), ("p", np.uint8)):
            self._ds[k] = self._f.create_dataset(f"events/{k}", shape=(0,), maxshape=(None,), dtype=dt,
                                                 chunks=(self._chunk,), **self._filters)
        self._ms = self._f.create_dataset("ms_to_idx", shape=(0,), maxshape=(None,), dtype=np.uint64,
                                          chunks=(1 << 14,), **self._filters)
        self._check_storage()

    def _check_storage(self) -> None:
        """Raise the write failure the guarded file recorded, after discarding the file."""
        if self._raw.failure is not None:
            failure = self._raw.failure
            self.abort()
            raise self._out.failed(failure) from failure

    @property
    def num_events(self) -> int:
        """Events written so far."""
        return self._n

    @property
    def t_offset_us(self) -> int | None:
        """The ``/t_offset`` in use (``None`` until the first chunk when not given)."""
        return self._t_offset

    def append(self, events) -> None:
        """Append an :class:`EventStream` (or EVENT_DTYPE array) whose first t ≥ the last written t."""
        if self._closed:
            raise RecordingError(f"{where(self.path)}writer is closed")
        if isinstance(events, EventStream):
            stream = events
        elif self._size is None:
            raise RecordingError(f"{where(self.path)}pass width/height to the writer or append EventStreams")
        else:
            stream = EventStream.from_structured(np.asarray(events), *self._size, source=str(self.path))
        if self._size is None:
            self._size = (stream.width, stream.height)
        elif (stream.width, stream.height) != self._size:
            raise RecordingError(
                f"{where(self.path)}stream sensor {stream.width}x{stream.height} differs from the writer's "
                f"{self._size[0]}x{self._size[1]}"
            )
        n = len(stream)
        if n == 0:
            return
        t = stream.t
        if self._t_offset is None:
            self._t_offset = 0 if 0 <= t[0] and t[-1] < _UINT32_SPAN else int(t[0])
        if self._last_t is not None and t[0] < self._last_t:
            raise RecordingError(
                f"{where(self.path)}chunk starts at t = {t[0]} µs, before the last written event ({self._last_t} µs); "
                "append chunks in time order"
            )
        first, last = int(t[0]) - self._t_offset, int(t[-1]) - self._t_offset  # Python ints: no wrap-around
        if first < 0 or last >= _UINT32_SPAN:
            raise RecordingError(
                f"{where(self.path)}t - t_offset must fit uint32 [0, {_UINT32_SPAN - 1}] µs; chunk spans "
                f"[{first}, {last}] µs relative to t_offset = {self._t_offset} (pass t_offset_us or split the file)"
            )
        rel = t - np.int64(self._t_offset)
        a, b = self._n, self._n + n
        for k, values in (("x", stream.x), ("y", stream.y), ("t", rel.astype(np.uint32)), ("p", stream.p)):
            self._ds[k].resize((b,))
            self._ds[k][a:b] = values
        last_ms = int(rel[-1]) // 1000
        if last_ms >= self._next_ms:
            m = np.arange(self._next_ms, last_ms + 1, dtype=np.int64)
            idx = a + np.searchsorted(rel, m * 1000, side="left")
            self._write_ms(idx)
        self._n = b
        self._last_t = int(t[-1])
        self._check_storage()

    def _write_ms(self, idx: np.ndarray) -> None:
        m0 = self._next_ms
        self._ms.resize((m0 + idx.size,))
        self._ms[m0:] = idx.astype(np.uint64)
        self._next_ms = m0 + idx.size

    def close(self) -> None:
        """Finish ``ms_to_idx`` and ``t_offset`` and move the file into place."""
        if self._closed:
            return
        self._write_ms(np.array([self._n], dtype=np.int64))
        self._f.create_dataset("t_offset", data=np.int64(self._t_offset or 0))
        if self._size is not None:
            self._f.attrs["width"], self._f.attrs["height"] = self._size
        self._f.close()
        self._raw.close()
        self._closed = True
        if self._raw.failure is not None:
            raise self._out.failed(self._raw.failure) from self._raw.failure
        self._out.commit()

    def abort(self) -> None:
        """Discard the temporary file."""
        if not self._closed:
            self._closed = True
            self._f.close()
            self._raw.close()
        self._out.discard()

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        if exc_type is None:
            self.close()
        else:
            self.abort()
        return False


def write_h5(path, stream: EventStream, *, t_offset_us: int | None = None, compression: str | None = "blosc",
             chunk_events: int = DEFAULT_CHUNK_EVENTS, overwrite: bool = False) -> None:
    """Write one :class:`EventStream` as a DSEC ``events.h5`` (see :class:`H5EventWriter`)."""
    if not isinstance(stream, EventStream):
        raise RecordingError(f"{where(path)}stream must be an EventStream, got {type(stream).__name__}")
    with H5EventWriter(path, width=stream.width, height=stream.height, t_offset_us=t_offset_us,
                       compression=compression, chunk_events=chunk_events, overwrite=overwrite) as w:
        step = 1 << 22
        for a in range(0, len(stream), step):
            w.append(stream[a:a + step])


def read_h5(path, start_us: int | None = None, end_us: int | None = None, *, sensor_size=None) -> EventStream:
    """Events of a one-camera DSEC file with ``start_us <= t < end_us`` (t relative to ``/t_offset``)."""
    with read_h5_recording(path, sensor_size=sensor_size) as rec:
        if len(rec.cameras) != 1:
            raise RecordingError(f"{where(path)}holds cameras {list(rec.cameras)}; use hybridstereo.io.open")
        return rec.events(rec.cameras[0], start_us, end_us)
