"""AEDAT4 (iniVation DV) mono and stereo recordings: events, APS frames and triggers.

Reading goes through dv-processing's ``MonoCameraRecording`` (one per camera, so
the two cameras of a stereo file stay apart and windows are read packet-wise via
``getEventsTimeRange``). Before any byte reaches dv's C++, the header and the
stream description are checked with faery's (memory-safe) decoder.

Writing uses faery's encoder for events and triggers (numpy-native, fast) or
dv-processing's ``MonoCameraWriter``/``StereoCameraWriter`` when APS frames are
written (faery cannot build frames; dv pushes events one by one, ~0.5–2 Mev/s).
Both write the stream description DV itself writes (``source`` = camera name,
``sizeX``/``sizeY``, ``tsOffset``), so DV and dv-processing read our files.

AEDAT4 timestamps are absolute µs. ``Recording.t_offset_us`` is the earliest
camera ``tsOffset`` (DV's time origin of the camera) when stored, else the earliest
timestamp in the file.
"""

from __future__ import annotations

import contextlib
import gc
import struct
from pathlib import Path
from typing import Mapping
from xml.etree import ElementTree

import numpy as np

from .._atomic import PendingOutput
from ..events import EVENT_DTYPE, EventStream
from ._errors import RecordingError, StorageError, where
from ._recording import (TRIGGER_DTYPE, CameraSource, Recording, check_sensor_size, resolve_sensor_size,
                         validate_events)

AEDAT4_MAGIC = b"#!AER-DAT4.0"
#: DV's TriggerType values (``Recording.triggers(camera)["type"]``).
TRIGGER_TYPES = {
    "TIMESTAMP_RESET": 0, "EXTERNAL_SIGNAL_RISING_EDGE": 1, "EXTERNAL_SIGNAL_FALLING_EDGE": 2,
    "EXTERNAL_SIGNAL_PULSE": 3, "EXTERNAL_GENERATOR_RISING_EDGE": 4, "EXTERNAL_GENERATOR_FALLING_EDGE": 5,
    "APS_FRAME_START": 6, "APS_FRAME_END": 7, "APS_EXPOSURE_START": 8, "APS_EXPOSURE_END": 9,
}
_TYPE_IDS = {"EVTS": "events", "FRME": "frames", "TRIG": "triggers", "IMUS": "imu"}
_FAR_FUTURE_US = 2**62
_INT64_MAX = 2**63 - 1
#: Events per AEDAT4 packet written (dv decompresses whole packets for a window).
DEFAULT_PACKET_EVENTS = 10_000


def _dv():
    import dv_processing

    return dv_processing


# ---------------------------------------------------------------------------------------- header
class _StreamInfo:
    __slots__ = ("track_id", "kind", "name", "source", "size", "ts_offset", "start_t", "end_t", "count")

    def __init__(self, track_id, kind, name, source, size, ts_offset):
        self.track_id, self.kind, self.name, self.source = track_id, kind, name, source
        self.size, self.ts_offset = size, ts_offset
        self.start_t = self.end_t = None
        self.count = 0


def _attr(node, key):
    a = node.attributes.get(key)
    return None if a is None else a.value


def _check_io_header(path, data: bytes, size: int) -> None:
    """Walk the IOHeader flatbuffer (bounds, data-table position, UTF-8 XML description).

    faery aborts the whole process on a description that is not UTF-8, so this runs first.
    """
    def fail(what):
        raise RecordingError(f"{where(path)}corrupted AEDAT4 header: {what}")

    preamble = AEDAT4_MAGIC + b"\r\n"
    start = len(preamble) + 4
    if len(data) < start + 8 or not data.startswith(preamble):
        fail("file too short or no line break after the version")
    (hsize,) = struct.unpack_from("<I", data, len(preamble))
    end = start + hsize
    if hsize < 8 or end > min(size, len(data)):
        fail(f"header size {hsize} does not fit the {size}-byte file")

    def u32(pos):
        if not start <= pos <= end - 4:
            fail(f"offset {pos} outside the header")
        return struct.unpack_from("<I", data, pos)[0]

    table = start + u32(start)
    u32(table)  # bounds check of the root table
    vtable = table - struct.unpack_from("<i", data, table)[0]
    if not start <= vtable <= end - 4:
        fail("bad vtable")
    vsize = struct.unpack_from("<H", data, vtable)[0]
    if vsize < 10 or vtable + vsize > end:
        fail("vtable too small (no description field)")
    off_table, off_info = struct.unpack_from("<HH", data, vtable + 6)
    if off_table:
        if table + off_table + 8 > end:
            fail("data-table position outside the header")
        pos = struct.unpack_from("<q", data, table + off_table)[0]
        if pos != -1 and not 0 < pos <= size:
            fail(f"data table at byte {pos} is outside the {size}-byte file (truncated?)")
    if not off_info:
        fail("no stream description")
    s_pos = table + off_info + u32(table + off_info)
    n = u32(s_pos)
    if s_pos + 4 + n > end:
        fail("description string runs past the header")
    try:
        text = data[s_pos + 4:s_pos + 4 + n].decode("utf-8")
        ElementTree.fromstring(text)
    except (UnicodeDecodeError, ElementTree.ParseError) as exc:
        fail(f"stream description is not valid UTF-8 XML ({exc})")


def inspect_aedat4(path, *, check_packets: bool = True) -> list[_StreamInfo]:
    """Check an AEDAT4 file's header, stream description and packet table (no dv C++ involved).

    With ``check_packets`` every packet is also decoded once by faery (LZ4/zstd
    checksums, flatbuffer bounds) and discarded: dv-processing can loop forever on a
    corrupted LZ4 block, so nothing reaches it unchecked. This costs one sequential
    decode of the file (faery: tens of Mev/s); pass ``False`` only for trusted files.

    Returns one entry per stream with its type, name, camera (``source``), size,
    ``tsOffset`` and time span from the file's data table.
    """
    p = Path(path)
    if not p.is_file():
        raise RecordingError(f"{where(path)}no such file")
    size = p.stat().st_size
    with open(p, "rb") as fh:
        head = fh.read(len(AEDAT4_MAGIC))
        if head != AEDAT4_MAGIC:
            raise RecordingError(f"{where(path)}not an AEDAT4 file (header {head!r}, expected {AEDAT4_MAGIC!r})")
        fh.seek(0)
        _check_io_header(path, fh.read(1 << 20), size)
    import faery

    try:
        with faery.aedat.Decoder(p) as dec:
            description = dec.description()
            tracks = {t.id: t for t in dec.tracks()}
            table = dec.file_data_definitions()
            if check_packets:
                for _ in dec:
                    pass
    except (KeyboardInterrupt, SystemExit, GeneratorExit):
        raise
    except BaseException as exc:  # faery's Rust decoder: RuntimeError & co, and pyo3 PanicException (a BaseException)
        raise RecordingError(f"{where(path)}corrupted or truncated AEDAT4 file (header, description or a packet): "
                             f"{exc}") from None
    outinfo = [n for n in description if n.name == "outInfo"]
    if not outinfo:
        raise RecordingError(f"{where(path)}AEDAT4 description has no outInfo node (no streams)")
    streams = {}
    for node in outinfo[0].nodes:
        try:
            track_id = int(node.name)
        except ValueError:
            raise RecordingError(f"{where(path)}stream node {node.name!r} is not a numeric stream id") from None
        tid = _attr(node, "typeIdentifier")
        info = next((c for c in node.nodes if c.name == "info"), None)
        source = _attr(info, "source") if info is not None else None
        sx = _attr(info, "sizeX") if info is not None else None
        sy = _attr(info, "sizeY") if info is not None else None
        ts_off = _attr(info, "tsOffset") if info is not None else None
        kind = _TYPE_IDS.get(tid)
        if kind is None:
            continue
        dims = None
        if sx is not None and sy is not None:
            try:
                dims = check_sensor_size((int(sx), int(sy)), path)
            except (TypeError, ValueError):
                raise RecordingError(f"{where(path)}stream {track_id}: bad sizeX/sizeY {sx!r}, {sy!r}") from None
        try:
            ts_off = None if ts_off is None else int(ts_off)
        except (TypeError, ValueError):
            ts_off = None
        name = _attr(node, "originalOutputName") or f"{kind}{track_id}"
        streams[track_id] = _StreamInfo(track_id, kind, str(name), None if source is None else str(source), dims, ts_off)
    for d in table:
        if d.byte_offset < 0 or d.byte_offset + d.size > size:
            raise RecordingError(
                f"{where(path)}packet at byte {d.byte_offset} (+{d.size}) lies beyond the end of the file "
                f"({size} bytes): truncated"
            )
        s = streams.get(d.track_id)
        if s is None:
            if d.track_id not in tracks:
                raise RecordingError(f"{where(path)}data table names stream {d.track_id}, absent from the description")
            continue
        if d.end_t < d.start_t:
            raise RecordingError(f"{where(path)}packet of stream {d.track_id} ends before it starts (corrupted table)")
        s.start_t = d.start_t if s.start_t is None else min(s.start_t, d.start_t)
        s.end_t = d.end_t if s.end_t is None else max(s.end_t, d.end_t)
        s.count += d.elements_count
    return list(streams.values())


# ---------------------------------------------------------------------------------------- reading
class Aedat4Source(CameraSource):
    """One camera of an AEDAT4 file read through dv-processing (raw t = absolute µs)."""

    def __init__(self, path, camera: str, events: _StreamInfo, frames: _StreamInfo | None,
                 triggers: _StreamInfo | None, *, sensor_size=None, single_camera: bool = False):
        self.path, self.name = path, camera
        self._ev, self._fr, self._tr = events, frames, triggers
        self.t_offset_us = 0
        for info in (events, frames, triggers):  # reads cover [0, 2^62) µs: nothing outside may be dropped silently
            if info is not None and info.start_t is not None and not 0 <= info.start_t <= info.end_t < _FAR_FUTURE_US:
                raise RecordingError(
                    f"{where(path)}camera '{camera}': {info.kind} stream {info.track_id} has timestamps "
                    f"[{info.start_t}, {info.end_t}] µs, outside [0, {_FAR_FUTURE_US}) (corrupted packet table?)"
                )
        try:
            dv = _dv()
            self._rec = (dv.io.MonoCameraRecording(str(path)) if single_camera and events.source is None
                         else dv.io.MonoCameraRecording(str(path), camera))
        except RuntimeError as exc:
            raise RecordingError(f"{where(path)}dv-processing cannot open camera '{camera}': {exc}") from None
        self.width, self.height = resolve_sensor_size(path, events.size, sensor_size, self._guess_size,
                                                      stored_from="its sizeX/sizeY")

    def _call(self, what, fn, *args):
        try:
            return fn(*args)
        except RuntimeError as exc:
            raise RecordingError(
                f"{where(self.path)}camera '{self.name}': reading {what} failed (truncated or corrupted?): {exc}"
            ) from None

    def _guess_size(self):
        ev = self._raw(None, None)
        if ev.size == 0:
            return None
        return (int(ev["x"].max()) + 1, int(ev["y"].max()) + 1)

    def first_time_us(self) -> int | None:
        times = [s.start_t for s in (self._ev, self._fr, self._tr) if s is not None and s.start_t is not None]
        return min(times) if times else None

    def origin_us(self) -> int | None:
        """DV's ``tsOffset`` when stored and not after the first timestamp, else the first timestamp."""
        first = self.first_time_us()
        off = self._ev.ts_offset
        if off is not None and (first is None or off <= first):
            return off
        return first

    def time_range(self):
        if self._ev.start_t is None or self._ev.count == 0:
            return None
        return (int(self._ev.start_t), int(self._ev.end_t) + 1)

    def _raw(self, start, end):
        start = 0 if start is None else max(int(start), 0)
        end = _FAR_FUTURE_US if end is None else min(int(end), _FAR_FUTURE_US)
        if end <= start:
            return np.empty(0, dtype=[("timestamp", "<i8"), ("x", "<i2"), ("y", "<i2"), ("polarity", "i1")])
        store = self._call("events", self._rec.getEventsTimeRange, start, end, self._ev.name)
        if store is None:
            return np.empty(0, dtype=[("timestamp", "<i8"), ("x", "<i2"), ("y", "<i2"), ("polarity", "i1")])
        return store.numpy()

    def read(self, start, end):
        raw = self._raw(start, end)
        for field in ("x", "y"):
            bad = raw[field] < 0
            if bad.any():
                i = int(np.flatnonzero(bad)[0])
                raise RecordingError(f"{where(self.path)}camera '{self.name}': negative {field} at index {i}")
        events = np.empty(raw.shape[0], dtype=EVENT_DTYPE)
        events["x"], events["y"], events["t"] = raw["x"], raw["y"], raw["timestamp"]
        events["p"] = raw["polarity"] != 0
        validate_events(events, self.width, self.height, self.path, self.name)
        return events

    def frames(self):
        if self._fr is None:
            return []
        frames = self._call("frames", self._rec.getFramesTimeRange, 0, _FAR_FUTURE_US, self._fr.name) or []
        out = []
        for f in frames:
            img = np.asarray(f.image)
            if img.ndim == 3 and img.shape[2] == 1:
                img = img[:, :, 0]
            out.append((int(f.timestamp), img.copy()))
        return out

    def triggers(self):
        if self._tr is None:
            return np.empty(0, dtype=TRIGGER_DTYPE)
        vec = self._call("triggers", self._rec.getTriggersTimeRange, 0, _FAR_FUTURE_US, self._tr.name) or []
        out = np.empty(len(vec), dtype=TRIGGER_DTYPE)
        for k, trig in enumerate(vec):
            kind = trig.type  # an int-like value in dv-processing 2.0, a Python enum in 2.1
            out[k] = (int(trig.timestamp), int(getattr(kind, "value", kind)))
        return out

    def close(self):
        self._rec = None


def read_aedat4(path, *, sensor_size=None, t_offset_us: int | None = None, check_packets: bool = True) -> Recording:
    """Open an AEDAT4 mono or stereo recording.

    Cameras are the ``source`` names of the event streams in file order (e.g.
    ``DAVIS346_LEFT``, ``DAVIS346_RIGHT``; ``"left"``/``"right"`` resolve from them).
    ``t_offset_us`` forces the time base (default: earliest ``tsOffset``, else the
    earliest timestamp). ``check_packets`` decodes every packet with faery first (see
    :func:`inspect_aedat4`).
    """
    path = Path(path)
    streams = inspect_aedat4(path, check_packets=check_packets)
    cameras: dict[str, dict] = {}
    for s in streams:
        cam = s.source if s.source is not None else "camera"
        slot = cameras.setdefault(cam, {})
        slot.setdefault(s.kind, s)
    cams = [c for c, slot in cameras.items() if "events" in slot]
    if not cams:
        raise RecordingError(f"{where(path)}AEDAT4 file has no event stream (streams: "
                             f"{[(s.kind, s.name, s.source) for s in streams]})")
    sources = []
    for c in cams:
        slot = cameras[c]
        sources.append(Aedat4Source(path, c, slot["events"], slot.get("frames"), slot.get("triggers"),
                                    sensor_size=sensor_size, single_camera=len(cams) == 1))
    if t_offset_us is None:
        origins = [s.origin_us() for s in sources if s.origin_us() is not None]
        t_offset_us = min(origins) if origins else 0
    return Recording(path, sources, t_offset_us=int(t_offset_us), format="aedat4")


# ---------------------------------------------------------------------------------------- writing
def _faery_description(cameras, frames: bool, triggers: bool, t_offset_us: int, compression):
    import faery

    A = faery.aedat
    comp = "NONE" if compression is None else compression.upper()
    nodes, ids, k = [], {}, 0
    for cam, (w, h) in cameras.items():
        kinds = [("events", "EVTS")] + ([("triggers", "TRIG")] if triggers else [])
        for kind, tid in kinds:
            info = {"source": A.DescriptionAttribute("string", cam),
                    "tsOffset": A.DescriptionAttribute("long", int(t_offset_us))}
            if kind == "events":
                info["sizeX"] = A.DescriptionAttribute("int", int(w))
                info["sizeY"] = A.DescriptionAttribute("int", int(h))
            attrs = {"compression": A.DescriptionAttribute("string", comp),
                     "originalOutputName": A.DescriptionAttribute("string", kind),
                     "typeIdentifier": A.DescriptionAttribute("string", tid)}
            nodes.append(A.DescriptionNode(str(k), f"/outInfo/{k}/", attrs,
                                           [A.DescriptionNode("info", f"/outInfo/{k}/info/", info, [])]))
            ids[(cam, kind)] = k
            k += 1
    return [A.DescriptionNode("outInfo", "/outInfo/", {}, nodes)], ids


class Aedat4Writer:
    """Write a mono or stereo AEDAT4 file (events, optional APS frames and triggers) in chunks.

    Parameters
    ----------
    path : path-like
        Output ``.aedat4``; written under a temporary name beside it (ending ``.aedat4``) and
        renamed on success. An existing file is replaced only with ``overwrite=True``; a
        failure (a full disk included: :class:`RecordingError`) removes the temporary.
    cameras : mapping of str to (width, height)
        Camera names in order (DV names such as ``"DAVIS346_LEFT"``) and sensor sizes.
    frames, triggers : bool
        Declare frame / trigger streams per camera.
    t_offset_us : int
        Written timestamps are stream t + ``t_offset_us`` (absolute µs, must be ≥ 0);
        stored as each stream's ``tsOffset`` so the reader restores stream t exactly.
    backend : {"auto", "faery", "dv"}
        ``"faery"``: numpy-native and fast, events and triggers only. ``"dv"``:
        dv-processing's own writer, needed for frames, events pushed one by one
        (slow: ~0.5–2 Mev/s), at most two cameras. ``"auto"``: dv when ``frames``.
    compression : {"lz4", "zstd", None}
    packet_events : int
        Events per packet (faery backend).
    overwrite : bool
        Replace an existing ``path``.
    """

    def __init__(self, path, cameras: Mapping[str, tuple[int, int]], *, frames: bool = False,
                 triggers: bool = False, t_offset_us: int = 0, backend: str = "auto",
                 compression: str | None = "lz4", packet_events: int = DEFAULT_PACKET_EVENTS,
                 overwrite: bool = False):
        if backend not in ("auto", "faery", "dv"):
            raise RecordingError(f"backend must be 'auto', 'faery' or 'dv', got {backend!r}")
        if compression not in ("lz4", "zstd", None):
            raise RecordingError(f"compression must be 'lz4', 'zstd' or None, got {compression!r}")
        if not isinstance(cameras, Mapping) or not cameras:
            raise RecordingError("cameras must be a non-empty mapping of name -> (width, height)")
        self._cameras = {str(c): check_sensor_size(size, path) for c, size in cameras.items()}
        if backend == "auto":
            backend = "dv" if frames else "faery"
        if backend == "faery" and frames:
            raise RecordingError("the faery backend cannot write APS frames; use backend='dv'")
        if backend == "dv" and len(self._cameras) > 2:
            raise RecordingError("dv-processing writes at most two cameras (mono or stereo); use backend='faery'")
        if not isinstance(t_offset_us, (int, np.integer)) or t_offset_us < 0:
            raise RecordingError(f"t_offset_us must be a non-negative integer (AEDAT4 times are ≥ 0), got {t_offset_us!r}")
        if not isinstance(packet_events, (int, np.integer)) or packet_events <= 0:
            raise RecordingError(f"packet_events must be a positive integer, got {packet_events!r}")
        if Path(path).suffix.lower() != ".aedat4":
            raise RecordingError(f"{where(path)}AEDAT4 output must end in .aedat4 (dv-processing requires it)")
        self._out = PendingOutput(path, overwrite=overwrite, error=RecordingError, storage=StorageError,
                                  suffix=".aedat4")
        self.path, self._tmp = self._out.target, self._out.tmp
        self._backend, self._frames, self._triggers = backend, frames, triggers
        self._offset = int(t_offset_us)
        self._packet = int(packet_events)
        self._last = {c: None for c in self._cameras}
        self._last_frame = {c: None for c in self._cameras}
        self._closed = False
        try:
            self._open(compression)
        except BaseException as exc:
            self._closed = True
            failure = self._failure(exc)
            if failure is exc:
                raise
            raise failure from exc

    def _failure(self, exc: BaseException) -> BaseException:
        """Remove the temporary file; the error to raise for ``exc`` (I/O failures become RecordingError)."""
        if isinstance(exc, RuntimeError):  # faery and dv report I/O errors (a full disk) as RuntimeError
            self._out.discard()
            return StorageError(f"{where(self.path)}writing failed: {exc}; nothing was written")
        return self._out.failed(exc)

    def _guarded(self, fn, *args) -> None:
        """Run a write of the encoder; on an I/O failure discard the file and raise RecordingError."""
        try:
            fn(*args)
        except (OSError, RuntimeError) as exc:
            self._abandon()
            raise self._failure(exc) from exc

    def _abandon(self) -> None:
        self._closed = True
        with contextlib.suppress(OSError, RuntimeError):  # the file is discarded: its close errors do not matter
            self._finish()

    def _open(self, compression) -> None:
        backend = self._backend
        if backend == "faery":
            import faery

            desc, self._ids = _faery_description(self._cameras, self._frames, self._triggers, self._offset,
                                                 compression)
            comp = None if compression is None else (faery.aedat.LZ4_DEFAULT if compression == "lz4"
                                                     else faery.aedat.ZSTD_DEFAULT)
            self._enc = faery.aedat.Encoder(self._tmp, desc, comp)
            self._enc.__enter__()
            self._faery_dtype = faery.EVENTS_DTYPE
        else:
            dv = _dv()
            ctype = {"lz4": dv.CompressionType.LZ4, "zstd": dv.CompressionType.ZSTD,
                     None: dv.CompressionType.NONE}[compression]
            configs = []
            for cam, size in self._cameras.items():
                cfg = dv.io.MonoCameraWriter.Config(cam, ctype)
                cfg.addEventStream(size, "events", cam)
                cfg.addStreamMetadata("events", ("tsOffset", str(self._offset)))
                if self._frames:
                    cfg.addFrameStream(size, "frames", cam)
                if self._triggers:
                    cfg.addTriggerStream("triggers", cam)
                configs.append(cfg)
            if len(configs) == 1:
                self._dv_writers = {next(iter(self._cameras)): dv.io.MonoCameraWriter(str(self._tmp), configs[0])}
                self._dv_root = self._dv_writers
            else:
                stereo = dv.io.StereoCameraWriter(str(self._tmp), configs[0], configs[1])
                names = list(self._cameras)
                self._dv_root = stereo
                self._dv_writers = {names[0]: stereo.left, names[1]: stereo.right}

    def _check(self, camera):
        if self._closed:
            raise RecordingError(f"{where(self.path)}writer is closed")
        if camera not in self._cameras:
            raise RecordingError(f"{where(self.path)}unknown camera {camera!r}; declared {list(self._cameras)}")

    def append_events(self, camera: str, events: EventStream) -> None:
        """Append a time-ordered chunk of ``camera``'s events."""
        self._check(camera)
        if not isinstance(events, EventStream):
            raise RecordingError(f"append_events: expected an EventStream, got {type(events).__name__}")
        if (events.width, events.height) != self._cameras[camera]:
            raise RecordingError(
                f"append_events({camera!r}): sensor {events.width}x{events.height} differs from "
                f"{self._cameras[camera][0]}x{self._cameras[camera][1]}"
            )
        if len(events) == 0:
            return
        first, last = int(events.t[0]) + self._offset, int(events.t[-1]) + self._offset  # Python ints: no wrap
        if first < 0 or last > _INT64_MAX:
            raise RecordingError(f"append_events({camera!r}): t + t_offset_us spans [{first}, {last}] µs; AEDAT4 "
                                 f"needs 0 <= t <= {_INT64_MAX}")
        t = events.t + np.int64(self._offset)
        last = self._last[camera]
        if last is not None and t[0] < last:
            raise RecordingError(
                f"append_events({camera!r}): chunk starts at {t[0] - self._offset} µs, before the last written "
                f"event ({last - self._offset} µs); append in time order"
            )
        self._last[camera] = int(t[-1])
        if self._backend == "faery":
            arr = np.empty(len(events), dtype=self._faery_dtype)
            arr["t"], arr["x"], arr["y"], arr["p"] = t, events.x, events.y, events.p.astype(bool)
            track = self._ids[(camera, "events")]
            for a in range(0, arr.size, self._packet):
                self._guarded(self._enc.write, track, arr[a:a + self._packet])
        else:
            dv = _dv()
            store = dv.EventStore()
            push = store.push_back
            for ti, xi, yi, pi in zip(t.tolist(), events.x.tolist(), events.y.tolist(),
                                      (events.p != 0).tolist()):
                push(ti, xi, yi, pi)
            self._guarded(self._dv_writers[camera].writeEvents, store, "events")

    def add_frame(self, camera: str, t_us: int, image) -> None:
        """Add an APS frame (uint8 [H, W]) at ``t_us`` (stream time; frames in time order)."""
        self._check(camera)
        if not self._frames:
            raise RecordingError("add_frame: the writer was created with frames=False")
        img = np.asarray(image)
        w, h = self._cameras[camera]
        if img.dtype != np.uint8 or img.shape != (h, w):
            raise RecordingError(f"add_frame: expected uint8 ({h}, {w}), found {img.dtype} {img.shape}")
        t = int(t_us) + self._offset
        if t < 0 or (self._last_frame[camera] is not None and t < self._last_frame[camera]):
            raise RecordingError(f"add_frame({camera!r}): t_us={t_us} is negative or before the previous frame")
        self._last_frame[camera] = t
        self._guarded(self._dv_writers[camera].writeFrame, _dv().Frame(t, np.ascontiguousarray(img)), "frames")

    def add_triggers(self, camera: str, t_us, types) -> None:
        """Add trigger records: ``t_us`` int [K] (stream time), ``types`` DV TriggerType values [K]."""
        self._check(camera)
        if not self._triggers:
            raise RecordingError("add_triggers: the writer was created with triggers=False")
        t = np.asarray(t_us)
        ty = np.asarray(types)
        if t.ndim != 1 or ty.shape != t.shape or t.dtype.kind not in "iu" or ty.dtype.kind not in "iu":
            raise RecordingError(f"add_triggers: t_us and types must be integer arrays of one length, "
                                 f"found {t.dtype} {t.shape} and {ty.dtype} {ty.shape}")
        if ty.size and (ty.min() < 0 or ty.max() > max(TRIGGER_TYPES.values())):
            raise RecordingError(f"add_triggers: types must be DV TriggerType values {TRIGGER_TYPES}")
        ta = t.astype(np.int64) + self._offset
        if ta.size and (ta.min() < 0 or (np.diff(ta) < 0).any()):
            raise RecordingError("add_triggers: times must be ≥ -t_offset_us and non-decreasing")
        if self._backend == "faery":
            arr = np.empty(t.size, dtype=[("t", "<u8"), ("source", "u1")])
            arr["t"], arr["source"] = ta, ty
            self._guarded(self._enc.write, self._ids[(camera, "triggers")], arr)
        else:
            dv = _dv()
            w = self._dv_writers[camera]
            for ti, yi in zip(ta.tolist(), ty.tolist()):
                self._guarded(w.writeTrigger, dv.Trigger(ti, dv.TriggerType(yi)), "triggers")

    def _finish(self) -> None:
        if self._backend == "faery":
            self._enc.__exit__(None, None, None)
            self._enc = None
        else:
            self._dv_writers = None
            self._dv_root = None
            gc.collect()  # dv flushes and closes the file in its destructor

    def close(self) -> None:
        """Flush and move the file into place."""
        if self._closed:
            return
        self._closed = True
        try:
            self._finish()
        except (OSError, RuntimeError) as exc:
            raise self._failure(exc) from exc
        self._out.commit()

    def abort(self) -> None:
        """Discard the temporary file."""
        if not self._closed:
            self._abandon()
        self._out.discard()

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        if exc_type is None:
            self.close()
        else:
            self.abort()
        return False


def write_aedat4(path, streams: Mapping[str, EventStream], *, frames: Mapping[str, list] | None = None,
                 triggers: Mapping[str, np.ndarray] | None = None, t_offset_us: int = 0, backend: str = "auto",
                 compression: str | None = "lz4", chunk_events: int = 1 << 20, overwrite: bool = False) -> None:
    """Write whole streams (dict camera -> EventStream) to AEDAT4; see :class:`Aedat4Writer`.

    ``frames``: camera -> list of ``(t_us, uint8 [H, W])``; ``triggers``: camera ->
    TRIGGER_DTYPE array (``t`` on the streams' time axis).
    """
    if not isinstance(streams, Mapping) or not all(isinstance(s, EventStream) for s in streams.values()):
        raise RecordingError("streams must be a mapping of camera name -> EventStream")
    frames = dict(frames or {})
    triggers = dict(triggers or {})
    with Aedat4Writer(path, {c: (s.width, s.height) for c, s in streams.items()}, frames=bool(frames),
                      triggers=bool(triggers), t_offset_us=t_offset_us, backend=backend,
                      compression=compression, overwrite=overwrite) as w:
        for cam, s in streams.items():
            for a in range(0, len(s), chunk_events):
                w.append_events(cam, s[a:a + chunk_events])
            for t, img in frames.get(cam, []):
                w.add_frame(cam, t, img)
            if cam in triggers:
                tr = np.asarray(triggers[cam])
                w.add_triggers(cam, tr["t"], tr["type"])
