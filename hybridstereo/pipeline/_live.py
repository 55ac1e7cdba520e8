"""Live stereo input over dv-processing's network stream (DV software, ``dv.io.NetworkWriter``).

Each camera is read by a thread (``dv.io.NetworkReader``) into a bounded
:class:`~hybridstereo.events.EventBuffer`; :class:`LiveRecording` offers the recordings'
``events(camera, start_us, end_us)`` over it. Times follow the event clock: t = camera time −
``t_offset_us``. A camera cannot be slowed down, so a run that falls behind skips *outputs*
(never events inside a window) and counts both.
"""

from __future__ import annotations

import collections
import threading
import time

import numpy as np

from ._errors import LiveSourceError, RunError

#: History kept per camera when no span is given (µs): the longest used history here is 0.55 s.
DEFAULT_SPAN_US = 2_000_000


def parse_url(url: str) -> tuple[str, int]:
    """``("HOST", PORT)`` of ``tcp://HOST:PORT``."""
    text = str(url)
    if not text.startswith("tcp://"):
        raise LiveSourceError(f"live source {text!r}: expected tcp://HOST:PORT")
    host, sep, port = text[len("tcp://"):].rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise LiveSourceError(f"live source {text!r}: expected tcp://HOST:PORT with a port in 1..65535")
    return host, int(port)


class _Feed(threading.Thread):
    """One camera: connect, read batches into an EventBuffer, reconnect after a disconnect."""

    def __init__(self, url: str, span_us: int, connect_timeout_s: float, reconnect: bool):
        super().__init__(daemon=True, name=f"hybridstereo-live {url}")
        self.url = url
        self.host, self.port = parse_url(url)
        self.span_us = span_us
        self.reconnect = reconnect
        self.lock = threading.Lock()
        self.stop_event = threading.Event()
        self.buffer = None
        self.name_ = None
        self.size = None
        self.first_us = None
        self.newest_us = None  # absolute µs of the newest event
        self.arrivals = collections.deque(maxlen=4096)  # (newest_us, perf_counter) per batch
        self.received = self.dropped = self.disconnects = self.reconnects = 0
        self.connected = False
        self.ended = False
        self.error = None
        self._reader = self._connect(connect_timeout_s)

    def _connect(self, timeout_s: float):
        import dv_processing as dv

        deadline = time.monotonic() + timeout_s
        while True:
            try:
                reader = dv.io.NetworkReader(self.host, self.port)
                break
            except RuntimeError as exc:
                if time.monotonic() >= deadline:
                    raise LiveSourceError(f"{self.url}: cannot connect ({' '.join(str(exc).split()[:4])}); is DV or a "
                                          "NetworkWriter publishing there?") from None
                time.sleep(0.05)
        if not reader.isEventStreamAvailable():
            raise LiveSourceError(f"{self.url}: the stream there carries no events")
        size = tuple(int(v) for v in reader.getEventResolution())
        if self.size is not None and size != self.size:
            raise LiveSourceError(f"{self.url}: the sensor changed from {self.size} to {size} on reconnect")
        self.size = size
        self.name_ = str(reader.getCameraName())
        if self.buffer is None:
            from ..events import EventBuffer

            self.buffer = EventBuffer(size[0], size[1], span_us=self.span_us)
        self.connected = True
        return reader

    def run(self) -> None:
        from ..events import EventFormatError, EventStream

        reader = self._reader
        while not self.stop_event.is_set():
            try:
                batch = reader.getNextEventBatch() if reader is not None else None
            except RuntimeError:
                batch = None
            if batch is None:
                if reader is not None and reader.isRunning():
                    time.sleep(0.0005)
                    continue
                if self.connected:
                    self.connected = False
                    self.disconnects += 1
                reader = None
                if not self.reconnect:
                    break
                try:
                    reader = self._connect(0.1)
                    self.reconnects += 1
                except LiveSourceError:
                    reader = None
                    time.sleep(0.05)
                continue
            events = batch.numpy()
            if events.size == 0:
                continue
            stream = EventStream.from_structured(events, self.size[0], self.size[1])
            now = time.perf_counter()
            with self.lock:
                try:
                    self.buffer.push(stream)
                except EventFormatError:  # older than what is held (a clock reset): cannot be placed
                    self.dropped += len(stream)
                    continue
                self.received += len(stream)
                if self.first_us is None:
                    self.first_us = int(stream.t_start_us)
                self.newest_us = int(stream.t_end_us)
                self.arrivals.append((self.newest_us, now))
        self.ended = True

    def arrival(self, t_abs: int) -> float | None:
        """perf_counter() when events at or after ``t_abs`` first arrived (None if not yet, or forgotten)."""
        with self.lock:
            for newest, when in self.arrivals:
                if newest > t_abs:
                    return when
        return None


class LiveRecording:
    """A live stereo source with the recordings' ``events(camera, start_us, end_us)`` interface.

    Use :func:`open_live`. ``cameras`` are ``("left", "right")``; ``camera_names`` holds the names
    the streams announce. Windows older than ``span_us`` before the newest event are gone.
    """

    is_live = True
    format = "dv-network"

    def __init__(self, feeds: dict, *, t_offset_us: int | None, path: str):
        self._feeds = feeds
        self._offset = t_offset_us
        self.path = path
        self.meta = {}

    @property
    def cameras(self) -> tuple[str, ...]:
        return tuple(self._feeds)

    @property
    def camera_names(self) -> dict:
        return {side: feed.name_ for side, feed in self._feeds.items()}

    def resolve_camera(self, camera: str) -> str:
        if camera in self._feeds:
            return camera
        for side, feed in self._feeds.items():
            if camera == feed.name_:
                return side
        raise RunError(f"{self.path}: no live camera {camera!r}; have {self.camera_names}")

    def camera_sensor_size(self, camera: str) -> tuple[int, int]:
        return self._feeds[self.resolve_camera(camera)].size

    @property
    def sensor_size(self) -> tuple[int, int]:
        return self.camera_sensor_size("left")

    def wait_for_events(self, timeout_s: float = 5.0) -> None:
        """Block until every camera has sent events (and fix ``t_offset_us`` to the earliest first event)."""
        deadline = time.monotonic() + timeout_s
        while any(f.first_us is None for f in self._feeds.values()):
            if time.monotonic() > deadline:
                silent = [s for s, f in self._feeds.items() if f.first_us is None]
                raise LiveSourceError(f"{self.path}: no events from {silent} within {timeout_s:g} s")
            time.sleep(0.002)
        if self._offset is None:
            self._offset = min(f.first_us for f in self._feeds.values())

    @property
    def t_offset_us(self) -> int:
        if self._offset is None:
            self.wait_for_events()
        return int(self._offset)

    def first_time_us(self) -> int | None:
        firsts = [f.first_us for f in self._feeds.values() if f.first_us is not None]
        return None if not firsts else min(firsts) - self.t_offset_us

    def newest_us(self) -> int | None:
        """The time (recording base) up to which every camera's events are in: min of newest + 1."""
        newest = [f.newest_us for f in self._feeds.values()]
        return None if any(n is None for n in newest) else min(newest) - self.t_offset_us

    def arrival(self, t_us: int) -> float | None:
        """perf_counter() when the last camera's events at or after ``t_us`` had arrived."""
        times = [f.arrival(t_us + self.t_offset_us) for f in self._feeds.values()]
        return None if any(t is None for t in times) else max(times)

    @property
    def ended(self) -> bool:
        """Every camera is disconnected (or its thread stopped)."""
        return all(f.ended or not f.connected for f in self._feeds.values())

    def events(self, camera: str, start_us=None, end_us=None):
        from ..events import EventStream

        feed = self._feeds[self.resolve_camera(camera)]
        off = self.t_offset_us
        lo = (feed.newest_us or 0) - feed.span_us if start_us is None else int(start_us) + off
        hi = (feed.newest_us or 0) + 1 if end_us is None else int(end_us) + off
        with feed.lock:
            window = feed.buffer.window(lo, hi)
        raw = np.array(window.events, copy=True)
        raw["t"] -= np.int64(off)
        return EventStream.from_structured(raw, feed.size[0], feed.size[1])

    def frames(self, camera: str):
        return []

    def stats(self) -> dict:
        """Events received and dropped, disconnects and reconnects, summed over the cameras (and per camera)."""
        per = {side: {"name": f.name_, "events_received": f.received, "events_dropped": f.dropped,
                      "disconnects": f.disconnects, "reconnects": f.reconnects} for side, f in self._feeds.items()}
        total = {k: sum(p[k] for p in per.values()) for k in ("events_received", "events_dropped", "disconnects",
                                                              "reconnects")}
        return {**total, "cameras": per}

    def close(self) -> None:
        for feed in self._feeds.values():
            feed.stop_event.set()
        for feed in self._feeds.values():
            feed.join(timeout=2.0)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False


def open_live(left_url: str, right_url: str, *, span_us: int | None = None, t_offset_us: int | None = None,
              connect_timeout_s: float = 5.0, reconnect: bool = True) -> LiveRecording:
    """Connect to two dv-processing network streams (``tcp://HOST:PORT``) as one stereo source.

    Parameters
    ----------
    left_url, right_url : str
        ``tcp://HOST:PORT`` of the left and right cameras' event streams (DV's "Network TCP
        server" output, or ``dv.io.NetworkWriter``).
    span_us : int, optional
        History kept per camera (default :data:`DEFAULT_SPAN_US`): at least the longest window a
        method reads plus how far processing may lag.
    t_offset_us : int, optional
        Absolute µs of t = 0; default the earliest first event of the two cameras.
    connect_timeout_s : float
        How long to retry the first connection.
    reconnect : bool
        Reconnect after a disconnect (counted in :meth:`LiveRecording.stats`).
    """
    import importlib.util

    if importlib.util.find_spec("dv_processing") is None:
        raise LiveSourceError("live input needs dv-processing: pip install 'hybridstereo[io]'")
    span = DEFAULT_SPAN_US if span_us is None else int(span_us)
    if span <= 0:
        raise RunError(f"span_us must be positive, got {span_us!r}")
    feeds = {}
    try:
        for side, url in (("left", left_url), ("right", right_url)):
            feeds[side] = _Feed(url, span, connect_timeout_s, reconnect)
    except BaseException:
        for f in feeds.values():
            f._reader = None
        raise
    for f in feeds.values():
        f.start()
    return LiveRecording(feeds, t_offset_us=t_offset_us, path=f"{left_url} + {right_url}")


def iterate_live(pipeline):
    """Outputs of a pipeline over a live source, on the event clock (see the module docstring).

    Output times: ``times_us`` as given, or the rate grid from the first time with the needed
    history. Output t is computed once every camera's events have passed t. With
    ``settings.realtime``, when more than one output is ready the older ones are skipped
    (``pipeline.live_stats["outputs_skipped"]``). Ends at ``end_us``, at the end of ``times_us``,
    or when every camera has been disconnected for ``settings.disconnect_timeout_s``.
    """
    from ._pipeline import DepthFrame  # noqa: F401 - the type yielded

    rec = pipeline.recording
    s = pipeline.settings
    timeout = s.disconnect_timeout_s
    rec.wait_for_events()
    first = pipeline.first_time_us(rec.first_time_us())
    if s.start_us is not None:
        first = max(first, int(s.start_us))
    times = None if s.times_us is None else [t for t in s.times_us if t >= first]
    period = s.period_us
    stats = {"outputs_skipped": 0}
    pipeline.live_stats = {**stats, **rec.stats()}
    index, k = 0, 0
    ended_since = None
    while True:
        if times is not None:
            if k >= len(times):
                break
            t = int(times[k])
        else:
            t = first + k * period
        if s.end_us is not None and t > s.end_us:
            break
        newest = rec.newest_us()
        if newest is None or newest <= t:
            if rec.ended:
                ended_since = ended_since or time.monotonic()
                if time.monotonic() - ended_since > timeout:
                    break
            else:
                ended_since = None
            time.sleep(0.001)
            continue
        ended_since = None
        if s.realtime:  # skip to the newest ready output when several are ready
            if times is not None:
                ready = k
                while ready + 1 < len(times) and times[ready + 1] < newest:
                    ready += 1
            else:
                ready = k + max(0, (newest - 1 - t) // period)
            if ready > k:
                stats["outputs_skipped"] += int(ready - k)
                k = int(ready)
                t = int(times[k]) if times is not None else first + k * period
        arrived = rec.arrival(t)
        frame = pipeline.process(t, index=index, arrived=arrived)
        pipeline.live_stats = {**stats, **rec.stats()}
        yield frame
        index += 1
        k += 1
    pipeline.live_stats = {**stats, **rec.stats()}
