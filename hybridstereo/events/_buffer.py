"""EventBuffer: the recent past of a live event feed, in bounded memory."""

from __future__ import annotations

from collections import deque

import numpy as np

from .._errors import EventFormatError
from ._dtype import EVENT_DTYPE
from ._stream import EventStream


class EventBuffer:
    """Keeps the events of the last ``span_us`` of a live feed for windowed reads.

    Chunks arrive with :meth:`push` in time order; chunks that end before
    ``newest − span_us`` are released, so memory is bounded by the event rate
    times the span. :meth:`window` returns any half-open window inside the span.

    Parameters
    ----------
    width, height : int
        Sensor size in pixels.
    span_us : int
        How much history (µs) to keep: at least the longest window a consumer reads.
    """

    def __init__(self, width: int, height: int, *, span_us: int):
        if not isinstance(span_us, (int, np.integer)) or span_us <= 0:
            raise EventFormatError(f"span_us must be a positive integer, got {span_us!r}")
        self.width, self.height, self.span_us = int(width), int(height), int(span_us)
        self._chunks: deque[EventStream] = deque()
        self._newest_us: int | None = None
        self._released_until_us: int | None = None  # newest timestamp among released events

    @property
    def newest_us(self) -> int | None:
        """Timestamp of the newest event pushed so far (µs), ``None`` before any."""
        return self._newest_us

    def __len__(self) -> int:
        return sum(len(c) for c in self._chunks)

    def push(self, chunk: EventStream) -> None:
        """Append the next chunk (its events must not be older than the newest one held)."""
        if (chunk.width, chunk.height) != (self.width, self.height):
            raise EventFormatError(f"chunk sensor {chunk.width}x{chunk.height} differs from the buffer's "
                                   f"{self.width}x{self.height}")
        if len(chunk) == 0:
            return
        if self._newest_us is not None and chunk.t_start_us < self._newest_us:
            raise EventFormatError(f"chunk starts at {chunk.t_start_us} µs, before the newest buffered event "
                                   f"({self._newest_us} µs); push chunks in time order")
        self._chunks.append(chunk)
        self._newest_us = chunk.t_end_us
        horizon = self._newest_us - self.span_us
        while self._chunks and self._chunks[0].t_end_us < horizon:
            self._released_until_us = self._chunks.popleft().t_end_us

    def window(self, start_us: int, end_us: int) -> EventStream:
        """Buffered events with ``start_us <= t < end_us``.

        Raises
        ------
        EventFormatError
            ``start_us`` is older than the span kept (those events were released).
        """
        if self._released_until_us is not None and start_us <= self._released_until_us:
            raise EventFormatError(f"window start {start_us} µs is older than the buffer keeps "
                                   f"(span {self.span_us} µs up to {self._newest_us} µs)")
        parts = [c.window(start_us, end_us) for c in self._chunks
                 if c.t_end_us >= start_us and c.t_start_us < end_us]
        if not parts:
            return EventStream._wrap(np.empty(0, dtype=EVENT_DTYPE), self.width, self.height)
        return parts[0] if len(parts) == 1 else EventStream.concatenate(parts)
