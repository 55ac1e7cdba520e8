"""2 × 10 M-event stereo stream written in chunks: exact round trips (slow; run ``pytest -m slow tests/io``)."""

import numpy as np
import pytest

from hybridstereo import EventStream
from hybridstereo.io import open
from hybridstereo.io.aedat4 import Aedat4Writer
from hybridstereo.io.dataset import SequenceWriter
from hybridstereo.io.rosbag import BagWriter

N = 10_000_000
CHUNK = 1_000_000


def big_stream(seed):
    rng = np.random.default_rng(seed)
    t = np.cumsum(rng.integers(0, 3, N))  # ~1 Mev/s for 10 s, many equal timestamps
    return EventStream.from_arrays(x=rng.integers(0, 346, N), y=rng.integers(0, 260, N), t=t,
                                   p=rng.integers(0, 2, N), width=346, height=260)


@pytest.fixture(scope="module")
def big_pair():
    return big_stream(1), big_stream(2)


def windows_equal(rec, name, s, window_us=997_000):
    end = int(s.t[-1]) + 1
    n = 0
    for a in range(0, end, window_us):
        part = rec.events(name, a, a + window_us)
        assert part.equals(s.window(a, a + window_us)), (name, a)
        n += len(part)
    assert n == len(s)


@pytest.mark.slow
def test_sequence_h5_chunked(tmp_path, big_pair):
    left, right = big_pair
    with SequenceWriter(tmp_path / "seq", width=346, height=260) as w:
        for a in range(0, N, CHUNK):
            w.append_events("left", left[a:a + CHUNK])
            w.append_events("right", right[a:a + CHUNK])
    with open(tmp_path / "seq") as rec:
        windows_equal(rec, "left", left)
        windows_equal(rec, "right", right)
        assert rec.events("right").equals(right)


@pytest.mark.slow
def test_aedat4_chunked(tmp_path, big_pair):
    left, right = big_pair
    with Aedat4Writer(tmp_path / "big.aedat4", {"DAVIS346_LEFT": (346, 260), "DAVIS346_RIGHT": (346, 260)},
                      t_offset_us=1_700_000_000_000_000) as w:
        for a in range(0, N, CHUNK):
            w.append_events("DAVIS346_LEFT", left[a:a + CHUNK])
            w.append_events("DAVIS346_RIGHT", right[a:a + CHUNK])
    with open(tmp_path / "big.aedat4") as rec:
        windows_equal(rec, "left", left)
        windows_equal(rec, "right", right)


@pytest.mark.slow
def test_rosbag_chunked(tmp_path, big_pair):
    left, right = big_pair
    path = tmp_path / "big.bag"
    with BagWriter(path, {"/dvs/left/events": (346, 260), "/dvs/right/events": (346, 260)},
                   t_offset_us=1_600_000_000_000_000, events_per_message=20_000) as w:
        for a in range(0, N, CHUNK):
            w.append_events("/dvs/left/events", left[a:a + CHUNK])
            w.append_events("/dvs/right/events", right[a:a + CHUNK])
    with open(path, t_offset_us=1_600_000_000_000_000) as rec:
        assert rec.events("left").equals(left)
        assert rec.events("right").equals(right)
        assert rec.events("right", 4_000_000, 4_050_000).equals(right.window(4_000_000, 4_050_000))
