"""ROS1 / ROS2 bags with ``dvs_msgs/EventArray`` (and ``sensor_msgs/Image``), read with rosbags.

No ROS install is needed: the ``dvs_msgs`` types are registered from their ``.msg``
definitions in a rosbags typestore. Event payloads are decoded straight from the
serialized bytes with ``np.frombuffer`` (ROS1: packed 13-byte records; ROS2 CDR:
16-byte aligned records after the first), never through per-event Python objects.

ROS times are absolute; ``Recording.t_offset_us`` is the earliest event or image
time, so ``stream.t`` starts near 0 and absolute µs = ``t + t_offset_us``.
Event times are converted as ``sec·10⁶ + nsec // 1000`` (exact for µs timestamps).
"""

from __future__ import annotations

import contextlib
import struct
from pathlib import Path
from typing import Mapping

import numpy as np

from .._atomic import PendingOutput
from ..events import EVENT_DTYPE, EventStream
from ._errors import RecordingError, StorageError, where
from ._recording import CameraSource, Recording, check_sensor_size, resolve_sensor_size, validate_events

EVENT_MSG = """\
uint16 x
uint16 y
time ts
bool polarity
"""
EVENT_ARRAY_MSG = """\
Header header
uint32 height
uint32 width
dvs_msgs/Event[] events
"""
EVENT_ARRAY_TYPE = "dvs_msgs/msg/EventArray"
IMAGE_TYPE = "sensor_msgs/msg/Image"
ROS1_MAGIC = b"#ROSBAG V2.0\n"

_ROS1_EVENT = np.dtype({"names": ["x", "y", "sec", "nsec", "p"], "formats": ["<u2", "<u2", "<u4", "<u4", "u1"],
                        "offsets": [0, 2, 4, 8, 12], "itemsize": 13})
# CDR: after the first event (which starts 4-aligned) every event starts ≡ 2 mod 4 and takes 16 bytes
_CDR_FIRST = _ROS1_EVENT
_CDR_REST = np.dtype({"names": ["x", "y", "sec", "nsec", "p"], "formats": ["<u2", "<u2", "<i4", "<u4", "u1"],
                      "offsets": [0, 2, 6, 10, 14], "itemsize": 15})


def typestore(ros: str = "ros1"):
    """A rosbags typestore (ROS1 Noetic or ROS2 Humble) with ``dvs_msgs/Event[Array]`` registered."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.ROS1_NOETIC if ros == "ros1" else Stores.ROS2_HUMBLE)
    types = {}
    types.update(get_types_from_msg(EVENT_MSG, "dvs_msgs/msg/Event"))
    types.update(get_types_from_msg(EVENT_ARRAY_MSG.replace("dvs_msgs/Event", "dvs_msgs/msg/Event"),
                                    EVENT_ARRAY_TYPE))
    store.register(types)
    return store


# ---------------------------------------------------------------------------------------- payloads
class _Payload:
    __slots__ = ("width", "height", "records", "first")

    def __init__(self, width, height, records, first=None):
        self.width, self.height, self.records, self.first = width, height, records, first


def _decode_ros1(data) -> _Payload:
    buf = memoryview(data)
    if len(buf) < 16:
        raise ValueError(f"message of {len(buf)} bytes is too short for an EventArray")
    (str_len,) = struct.unpack_from("<I", buf, 12)
    pos = 16 + str_len
    if pos + 12 > len(buf):
        raise ValueError("header frame_id runs past the end of the message")
    height, width, n = struct.unpack_from("<III", buf, pos)
    pos += 12
    if pos + 13 * n != len(buf):
        raise ValueError(f"{n} events need {13 * n} bytes, the message has {len(buf) - pos}")
    return _Payload(width, height, np.frombuffer(buf, dtype=_ROS1_EVENT, count=n, offset=pos))


def _decode_cdr(data) -> _Payload:
    buf = memoryview(data)
    if len(buf) < 4 + 8 + 4:
        raise ValueError(f"message of {len(buf)} bytes is too short for an EventArray")
    if bytes(buf[:2]) != b"\x00\x01":
        raise ValueError(f"unsupported CDR encapsulation {bytes(buf[:2]).hex()} (expected little-endian 0001)")
    rel = 8  # after stamp (sec, nanosec); positions below are relative to the CDR origin at byte 4
    (str_len,) = struct.unpack_from("<I", buf, 4 + rel)
    rel += 4 + str_len
    rel = (rel + 3) & ~3
    if 4 + rel + 12 > len(buf):
        raise ValueError("header frame_id runs past the end of the message")
    height, width, n = struct.unpack_from("<III", buf, 4 + rel)
    rel += 12
    start = 4 + rel
    if n == 0:
        return _Payload(width, height, np.empty(0, dtype=_CDR_REST))
    need = 13 if n == 1 else 14 + 16 * (n - 2) + 15
    if start + need > len(buf):
        raise ValueError(f"{n} events need {need} bytes, the message has {len(buf) - start}")
    first = np.frombuffer(buf, dtype=_CDR_FIRST, count=1, offset=start)
    rest = np.ndarray(shape=(n - 1,), dtype=_CDR_REST, buffer=buf, offset=start + 14, strides=(16,)) \
        if n > 1 else np.empty(0, dtype=_CDR_REST)
    return _Payload(width, height, rest, first)


def _times_us(records) -> np.ndarray:
    return records["sec"].astype(np.int64) * 1_000_000 + records["nsec"].astype(np.int64) // 1000


def _payload_events(p: _Payload, path, topic, msg) -> np.ndarray:
    parts = [p.records] if p.first is None else [p.first, p.records]
    n = sum(r.shape[0] for r in parts)
    out = np.empty(n, dtype=EVENT_DTYPE)
    k_ev = 0
    for r in parts:
        m = r.shape[0]
        out["x"][k_ev:k_ev + m] = r["x"]
        out["y"][k_ev:k_ev + m] = r["y"]
        out["t"][k_ev:k_ev + m] = _times_us(r)
        pol = r["p"]
        if m and pol.max() > 1:
            i = int(np.flatnonzero(pol > 1)[0])
            raise RecordingError(f"{where(path)}topic {topic}, message {msg}: polarity byte {pol[i]} at event "
                                 f"{k_ev + i} (bool must be 0 or 1)")
        out["p"][k_ev:k_ev + m] = pol
        k_ev += m
    return out


# ---------------------------------------------------------------------------------------- reading
def _open_reader(path: Path):
    """A rosbags reader (opened) and ``"ros1"``/``"ros2"``."""
    from rosbags import rosbag1, rosbag2

    if path.is_file() and path.suffix.lower() == ".bag":
        with open(path, "rb") as fh:
            head = fh.read(len(ROS1_MAGIC))
        if head != ROS1_MAGIC:
            raise RecordingError(f"{where(path)}not a ROS1 bag (header {head!r}, expected {ROS1_MAGIC!r})")
        reader, kind = rosbag1.Reader(path), "ros1"
    else:
        folder = path if path.is_dir() else path.parent
        if not (folder / "metadata.yaml").is_file():
            raise RecordingError(f"{where(path)}a ROS2 bag needs its folder with metadata.yaml ({folder})")
        reader, kind = rosbag2.Reader(folder), "ros2"
    try:
        reader.open()
    except Exception as exc:  # rosbags raises ReaderError, but also struct/yaml/sqlite errors on damaged bags
        raise RecordingError(f"{where(path)}rosbags cannot open the bag (truncated or corrupted?): {exc}") from None
    return reader, kind


class BagSource(CameraSource):
    """One ``dvs_msgs/EventArray`` topic, indexed per message at open and read message-wise."""

    def __init__(self, path, reader, kind: str, connection, *, images=None, sensor_size=None):
        self.path, self.name = path, connection.topic
        self._reader, self._kind, self._conn, self._images = reader, kind, connection, images
        self._decode = _decode_ros1 if kind == "ros1" else _decode_cdr
        self.t_offset_us = 0
        stamps, firsts, lasts, counts, sizes = [], [], [], [], set()
        for k, (_, stamp, data) in enumerate(self._messages([connection])):
            p = self._payload(data, k)
            parts = [r for r in (p.first, p.records) if r is not None and r.shape[0]]
            stamps.append(stamp)
            counts.append(sum(r.shape[0] for r in parts))
            firsts.append(_times_us(parts[0][:1])[0] if parts else np.iinfo(np.int64).max)
            lasts.append(_times_us(parts[-1][-1:])[0] if parts else np.iinfo(np.int64).min)
            if p.width and p.height:
                sizes.add((int(p.width), int(p.height)))
        if len(sizes) > 1:
            raise RecordingError(f"{where(path)}topic {self.name}: EventArray width/height change: {sorted(sizes)}")
        self._stamps = np.asarray(stamps, dtype=np.int64)
        self._first = np.asarray(firsts, dtype=np.int64)
        self._last = np.asarray(lasts, dtype=np.int64)
        self._counts = np.asarray(counts, dtype=np.int64)
        self._index = np.concatenate([[0], np.cumsum(self._counts)])
        nonempty = self._counts > 0
        if nonempty.any():
            f, l_ = self._first[nonempty], self._last[nonempty]
            bad = f[1:] < l_[:-1]
            if bad.any():
                k = int(np.flatnonzero(nonempty)[int(np.flatnonzero(bad)[0]) + 1])
                raise RecordingError(
                    f"{where(path)}topic {self.name}: field 't' decreases at index {self._index[k]} "
                    f"(message {k} starts before the previous one ends); events are not time-sorted"
                )
        self.width, self.height = resolve_sensor_size(path, sizes.pop() if sizes else None, sensor_size,
                                                      self._guess_size, stored_from="its EventArray width/height")

    def _messages(self, connections, start=None, stop=None):
        try:
            yield from self._reader.messages(connections=connections, start=start, stop=stop)
        except RecordingError:
            raise
        except Exception as exc:  # rosbags/lz4/bz2/sqlite errors on damaged data
            raise RecordingError(f"{where(self.path)}reading topic {self.name} failed (truncated or corrupted?): "
                                 f"{exc}") from None

    def _payload(self, data, k) -> _Payload:
        try:
            return self._decode(data)
        except ValueError as exc:
            raise RecordingError(f"{where(self.path)}topic {self.name}, message {k}: bad EventArray: {exc}") from None

    def _guess_size(self):
        ev = self._read_messages(np.arange(self._counts.size))
        if ev.size == 0:
            return None
        return (int(ev["x"].max()) + 1, int(ev["y"].max()) + 1)

    def first_time_us(self):
        nonempty = self._counts > 0
        return int(self._first[nonempty][0]) if nonempty.any() else None

    def time_range(self):
        nonempty = self._counts > 0
        if not nonempty.any():
            return None
        return (int(self._first[nonempty][0]), int(self._last[nonempty][-1]) + 1)

    def _read_messages(self, which: np.ndarray) -> np.ndarray:
        """Events of the messages with the given indices (ascending)."""
        if which.size == 0:
            return np.empty(0, dtype=EVENT_DTYPE)
        want = set(int(k) for k in which)
        lo, hi = int(self._stamps[which].min()), int(self._stamps[which].max())
        # message k is the k-th message of this connection in bag order; count within the stamp range
        # rosbags yields messages in bag-time order, the order of the index built at open
        k = int(np.searchsorted(self._stamps, lo, side="left"))
        parts = []
        for _, _, data in self._messages([self._conn], start=lo, stop=hi + 1):
            if k in want:
                parts.append(_payload_events(self._payload(data, k), self.path, self.name, k))
            k += 1
            if k > which[-1]:
                break
        events = np.concatenate(parts) if parts else np.empty(0, dtype=EVENT_DTYPE)
        return events

    def read(self, start, end):
        sel = self._counts > 0
        if start is not None:
            sel &= self._last >= start
        if end is not None:
            sel &= self._first < end
        which = np.flatnonzero(sel)
        ev = self._read_messages(which)
        t = ev["t"]
        i0 = 0 if start is None else int(np.searchsorted(t, start, side="left"))
        i1 = t.size if end is None else int(np.searchsorted(t, end, side="left"))
        offset = int(self._index[which[0]]) if which.size else 0
        validate_events(ev, self.width, self.height, self.path, self.name, index_offset=offset)
        return ev[i0:max(i0, i1)]

    def first_image_time_us(self) -> int | None:
        """Header stamp of the first image message (decoded from its first bytes only)."""
        if self._images is None:
            return None
        for _, _, data in self._messages([self._images]):
            buf = bytes(data[:16])
            if len(buf) < 12:
                raise RecordingError(f"{where(self.path)}image topic {self._images.topic}: message too short")
            sec, nsec = struct.unpack_from("<II", buf, 4)  # ROS1: after seq; CDR: after the encapsulation
            return sec * 1_000_000 + nsec // 1000
        return None

    def frames(self):
        if self._images is None:
            return []
        store = typestore(self._kind)
        deserialize = store.deserialize_ros1 if self._kind == "ros1" else store.deserialize_cdr
        out = []
        for k, (_, _, data) in enumerate(self._messages([self._images])):
            try:
                msg = deserialize(data, IMAGE_TYPE)
            except Exception as exc:  # rosbags raises several error types on malformed CDR/ROS1 bytes
                raise RecordingError(f"{where(self.path)}image topic {self._images.topic}, message {k}: {exc}") from None
            t = int(msg.header.stamp.sec) * 1_000_000 + int(msg.header.stamp.nanosec) // 1000
            out.append((t, _image_array(msg, self.path)))
        return out


def _image_array(msg, path) -> np.ndarray:
    channels = {"mono8": 1, "8UC1": 1, "bgr8": 3, "rgb8": 3, "8UC3": 3}.get(msg.encoding)
    if channels is None:
        raise RecordingError(f"{where(path)}unsupported image encoding {msg.encoding!r} (mono8/bgr8/rgb8)")
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    data = np.asarray(msg.data, dtype=np.uint8)
    if step < w * channels or data.size < h * step:
        raise RecordingError(f"{where(path)}image {w}x{h} step {step} does not fit its {data.size} bytes")
    img = data[: h * step].reshape(h, step)[:, : w * channels]
    return img.reshape(h, w) if channels == 1 else img.reshape(h, w, channels).copy()


def _namespace(topic: str) -> str:
    return topic.rsplit("/", 1)[0]


class _BagRecording(Recording):
    def __init__(self, reader, *args, **kwargs):
        self._reader = reader
        super().__init__(*args, **kwargs)

    def close(self) -> None:
        if self._reader is not None:
            self._reader.close()
            self._reader = None


def read_bag(path, *, sensor_size=None, topics=None, t_offset_us: int | None = None) -> Recording:
    """Open a ROS1 ``.bag`` or a ROS2 bag folder (or its ``.db3``/``.mcap``) with EventArray topics.

    Parameters
    ----------
    topics : sequence of str, optional
        Event topics to use (default: every ``dvs_msgs/EventArray`` topic, in bag order).
        Each becomes a camera named by its topic; ``sensor_msgs/Image`` topics in the
        same namespace (``/dvs/left/image_raw`` for ``/dvs/left/events``) give its frames.
    t_offset_us : int, optional
        Time base (absolute µs of t = 0); default the earliest event or image time.
    """
    path = Path(path)
    reader, kind = _open_reader(path)
    try:
        conns = list(reader.connections)
        event_conns = [c for c in conns if c.msgtype == EVENT_ARRAY_TYPE]
        if topics is not None:
            missing = [t for t in topics if t not in {c.topic for c in event_conns}]
            if missing:
                raise RecordingError(f"{where(path)}no EventArray topic {missing}; the bag has "
                                     f"{[c.topic for c in event_conns]}")
            event_conns = [c for t in topics for c in event_conns if c.topic == t]
        if not event_conns:
            raise RecordingError(
                f"{where(path)}no dvs_msgs/EventArray topic; topics: {[(c.topic, c.msgtype) for c in conns]}"
            )
        seen, unique = set(), []
        for c in event_conns:
            if c.topic not in seen:
                seen.add(c.topic)
                unique.append(c)
        images = {_namespace(c.topic): c for c in conns if c.msgtype == IMAGE_TYPE}
        sources = [BagSource(path, reader, kind, c, images=images.get(_namespace(c.topic)), sensor_size=sensor_size)
                   for c in unique]
        if t_offset_us is None:
            firsts = [s.first_time_us() for s in sources if s.first_time_us() is not None]
            for s in sources:
                t_img = s.first_image_time_us()
                if t_img is not None:
                    firsts.append(t_img)
            t_offset_us = min(firsts) if firsts else 0
        return _BagRecording(reader, path, sources, t_offset_us=int(t_offset_us), format=f"{kind}-bag")
    except BaseException:
        reader.close()
        raise


# ---------------------------------------------------------------------------------------- writing
def encode_event_array(events: np.ndarray, width: int, height: int, *, seq: int = 0, frame_id: str = "",
                       stamp_us: int | None = None, ros: str = "ros1") -> bytes:
    """Serialize one ``dvs_msgs/EventArray`` from an EVENT_DTYPE array with absolute-µs t (numpy, no objects)."""
    n = events.shape[0]
    t = events["t"].astype(np.int64)
    sec, usec = np.divmod(t, 1_000_000)
    stamp = int(t[-1]) if stamp_us is None and n else int(stamp_us or 0)
    ssec, susec = divmod(stamp, 1_000_000)
    fid = frame_id.encode()
    if ros == "ros1":
        rec = np.empty(n, dtype=_ROS1_EVENT)
        rec["x"], rec["y"], rec["sec"], rec["nsec"], rec["p"] = events["x"], events["y"], sec, usec * 1000, events["p"]
        head = struct.pack("<IIII", seq, ssec, susec * 1000, len(fid)) + fid + struct.pack("<III", height, width, n)
        return head + np.ascontiguousarray(rec).tobytes()
    head = b"\x00\x01\x00\x00" + struct.pack("<iII", ssec, susec * 1000, len(fid) + 1) + fid + b"\x00"
    head += b"\x00" * ((-(len(head) - 4)) % 4)
    head += struct.pack("<III", height, width, n)
    if n == 0:
        return head
    body = bytearray(14 + 16 * (n - 1) - 1) if n > 1 else bytearray(13)
    first = np.zeros(1, dtype=_CDR_FIRST)
    first["x"], first["y"], first["sec"], first["nsec"], first["p"] = (events["x"][0], events["y"][0], sec[0],
                                                                     usec[0] * 1000, events["p"][0])
    body[:13] = first.tobytes()
    if n > 1:
        rest = np.ndarray(shape=(n - 1,), dtype=_CDR_REST, buffer=body, offset=14, strides=(16,))
        rest["x"], rest["y"], rest["sec"] = events["x"][1:], events["y"][1:], sec[1:]
        rest["nsec"], rest["p"] = usec[1:] * 1000, events["p"][1:]
    return head + bytes(body)


class BagWriter:
    """Write ``dvs_msgs/EventArray`` topics chunk by chunk (ROS1 ``.bag`` or ROS2 bag folder).

    Each appended chunk is cut into messages of ``events_per_message`` events, serialized
    with numpy (:func:`encode_event_array`) and written at once, so memory stays bounded.
    A message's bag time is its last event time. Written event times are
    ``t + t_offset_us`` (absolute µs, must be ≥ 0).

    Parameters
    ----------
    path : path-like
        ``.bag`` file (ROS1) or bag folder (ROS2), written under a temporary name beside it and
        renamed into place by :meth:`close`; nothing is left when the ``with`` block fails
        (a full disk raises :class:`RecordingError`).
    topics : mapping of str to (width, height)
        Event topics (e.g. ``/dvs/left/events``) and their sensor sizes.
    overwrite : bool
        Replace an existing ``path`` (else it must not exist).

    Absolute times must fit ROS time: below 2^32 s (ROS1, unsigned seconds) or 2^31 s (ROS2).
    """

    def __init__(self, path, topics: Mapping[str, tuple[int, int]], *, t_offset_us: int = 0, ros: str = "ros1",
                 events_per_message: int = 10_000, overwrite: bool = False):
        from rosbags import rosbag1, rosbag2

        if ros not in ("ros1", "ros2"):
            raise RecordingError(f"ros must be 'ros1' or 'ros2', got {ros!r}")
        if not isinstance(topics, Mapping) or not topics:
            raise RecordingError("topics must be a non-empty mapping of topic -> (width, height)")
        if not isinstance(events_per_message, (int, np.integer)) or events_per_message <= 0:
            raise RecordingError(f"events_per_message must be a positive integer, got {events_per_message!r}")
        if isinstance(t_offset_us, bool) or not isinstance(t_offset_us, (int, np.integer)):
            raise RecordingError(f"{where(path)}t_offset_us must be an integer (µs), got {t_offset_us!r}")
        self._sizes = {t: check_sensor_size(size, path) for t, size in topics.items()}
        self._offset, self._ros, self._per_message = int(t_offset_us), ros, int(events_per_message)
        self._max_us = (2**32 if ros == "ros1" else 2**31) * 1_000_000 - 1
        self._out = PendingOutput(path, overwrite=overwrite, error=RecordingError, storage=StorageError)
        self.path = self._out.target
        tmp = self._out.tmp
        self._writer = rosbag1.Writer(tmp) if ros == "ros1" else rosbag2.Writer(tmp, version=9)
        self._guarded(self._writer.open)
        store = typestore(ros)
        self._conns = {t: self._writer.add_connection(t, EVENT_ARRAY_TYPE, typestore=store) for t in topics}
        self._seq = {t: 0 for t in topics}
        self._last = {t: None for t in topics}
        self._closed = False

    def append_events(self, topic: str, events: EventStream) -> None:
        """Append a time-ordered chunk of ``topic``'s events."""
        if self._closed:
            raise RecordingError(f"{where(self.path)}writer is closed")
        if topic not in self._conns:
            raise RecordingError(f"{where(self.path)}unknown topic {topic!r}; declared {list(self._conns)}")
        if not isinstance(events, EventStream) or (events.width, events.height) != self._sizes[topic]:
            raise RecordingError(f"append_events({topic!r}): expected an EventStream of sensor "
                                 f"{self._sizes[topic][0]}x{self._sizes[topic][1]}")
        if len(events) == 0:
            return
        t0, t1 = int(events.t[0]) + self._offset, int(events.t[-1]) + self._offset
        if t0 < 0:
            raise RecordingError(f"append_events({topic!r}): t + t_offset_us = {t0} < 0; ROS times need t ≥ 0")
        if t1 > self._max_us:
            raise RecordingError(f"append_events({topic!r}): t + t_offset_us = {t1} µs is beyond {self._ros.upper()} "
                                 f"time (at most {self._max_us} µs)")
        if self._last[topic] is not None and t0 < self._last[topic]:
            raise RecordingError(f"append_events({topic!r}): chunk starts before the last written event; "
                                 "append in time order")
        ev = events.events
        w, h = self._sizes[topic]
        for a in range(0, len(ev), self._per_message):
            chunk = ev[a:a + self._per_message].copy()
            chunk["t"] += np.int64(self._offset)
            data = encode_event_array(chunk, w, h, seq=self._seq[topic], ros=self._ros)
            try:
                self._writer.write(self._conns[topic], int(chunk["t"][-1]) * 1000, data)
            except OSError as exc:
                self.abort()
                raise self._out.failed(exc) from exc
            self._seq[topic] += 1
        self._last[topic] = int(ev["t"][-1]) + self._offset

    def _guarded(self, call) -> None:
        """Run a writer call; a failure removes the partial output and raises the typed error."""
        try:
            call()
        except BaseException as exc:
            failure = self._out.failed(exc)
            if failure is exc:
                raise
            raise failure from exc

    def close(self) -> None:
        """Finish the bag and move it into place."""
        if self._closed:
            return
        self._closed = True
        self._guarded(self._writer.close)
        self._out.commit()

    def abort(self) -> None:
        """Close and delete what was written."""
        if not self._closed:
            self._closed = True
            with contextlib.suppress(Exception):  # the bag is discarded: its own close errors do not matter
                self._writer.close()
        self._out.discard()

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        if exc_type is None:
            self.close()
        else:
            self.abort()
        return False


def write_bag(path, streams: Mapping[str, EventStream], *, t_offset_us: int = 0, ros: str = "ros1",
              events_per_message: int = 10_000, overwrite: bool = False) -> None:
    """Write whole streams (dict topic -> EventStream) as ``dvs_msgs/EventArray`` topics; see :class:`BagWriter`."""
    if not isinstance(streams, Mapping) or not streams or not all(isinstance(s, EventStream) for s in streams.values()):
        raise RecordingError("streams must be a non-empty mapping of topic -> EventStream")
    with BagWriter(path, {t: (s.width, s.height) for t, s in streams.items()}, t_offset_us=t_offset_us, ros=ros,
                   events_per_message=events_per_message, overwrite=overwrite) as w:
        for topic, s in streams.items():
            w.append_events(topic, s)
