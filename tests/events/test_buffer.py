"""EventBuffer: windows of a live feed equal windows of the whole stream; memory stays bounded."""

import numpy as np
import pytest

from hybridstereo import EventFormatError
from hybridstereo.events import EventBuffer


def test_windows_match_the_whole_stream_and_old_chunks_are_released(slanted_pair):
    left, _, _ = slanted_pair
    buffer = EventBuffer(left.width, left.height, span_us=20_000)
    sizes = []
    for end in range(1_000, 50_001, 1_000):
        buffer.push(left.window(end - 1_000, end))
        sizes.append(len(buffer))
        if end >= 20_000:
            assert buffer.window(end - 15_000, end).equals(left.window(end - 15_000, end))
    assert max(sizes) <= len(left.window(0, 23_000))  # never much more than the span
    with pytest.raises(EventFormatError, match="older than the buffer keeps"):
        buffer.window(0, 10_000)


def test_push_checks_order_and_sensor(slanted_pair):
    left, _, _ = slanted_pair
    buffer = EventBuffer(left.width, left.height, span_us=5_000)
    buffer.push(left.window(10_000, 20_000))
    with pytest.raises(EventFormatError, match="time order"):
        buffer.push(left.window(0, 10_000))
    with pytest.raises(EventFormatError, match="sensor"):
        buffer.push(left.crop(0, 0, 10, 10, recentre=True))
    assert len(buffer.window(30_000, 40_000)) == 0
    with pytest.raises(EventFormatError, match="span_us"):
        EventBuffer(10, 10, span_us=0)
    assert np.all(buffer.window(12_000, 13_000).t >= 12_000)
