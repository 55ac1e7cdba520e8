"""Text/CSV and .npy/.npz: exact round trips, unit detection, column headers, typed errors."""

import struct

import numpy as np
import pytest

from hybridstereo.io import RecordingError, SensorSizeWarning, open
from hybridstereo.io.text import write_npz, write_text


@pytest.mark.parametrize("t_unit,delimiter", [("us", " "), ("s", " "), ("s", ","), ("us", "\t")])
def test_text_round_trip_exact(tmp_path, stream, t_unit, delimiter):
    path = tmp_path / "events.txt"
    write_text(path, stream, t_unit=t_unit, delimiter=delimiter)
    with open(path) as rec:
        assert rec.t_unit == t_unit and rec.sensor_size == (346, 260)
        assert rec.events("events").equals(stream)


def test_e2vid_v2e_conventions(tmp_path):
    path = tmp_path / "v2e.txt"
    path.write_text("# v2e output\n# t x y p\n0.000010 3 4 1\n0.0000204 5 6 0\n1e-4 7 1 1\n")
    with pytest.warns(SensorSizeWarning):
        rec = open(path)
    assert rec.t_unit == "s" and rec.sensor_size == (8, 7)
    ev = rec.events("events")
    np.testing.assert_array_equal(ev.t, [10, 20, 100])
    np.testing.assert_array_equal(ev.x, [3, 5, 7])
    path = tmp_path / "e2vid.txt"
    path.write_text("240 180\n100 1 2 -1\n150 3 4 1\n")
    with open(path) as rec:
        assert rec.t_unit == "us" and rec.sensor_size == (240, 180)
        np.testing.assert_array_equal(rec.events("events").p, [0, 1])


def test_csv_column_header(tmp_path):
    path = tmp_path / "events.csv"
    path.write_text("x,y,polarity,timestamp\n1,2,1,5\n3,4,0,9\n")
    with open(path, sensor_size=(10, 10)) as rec:
        ev = rec.events("events")
        np.testing.assert_array_equal(ev.t, [5, 9])
        np.testing.assert_array_equal(ev.x, [1, 3])
        np.testing.assert_array_equal(ev.p, [1, 0])


def test_nanoseconds_detected(tmp_path):
    path = tmp_path / "ns.txt"
    path.write_text("1650000000000001000 1 1 1\n1650000000000002000 2 2 0\n")
    with open(path, sensor_size=(4, 4)) as rec:
        assert rec.t_unit == "ns"
        np.testing.assert_array_equal(rec.events("events").t, [1650000000000001, 1650000000000002])


@pytest.mark.parametrize("content,expect", [
    ("346 260\n10 1 2 1\n5 1 2 1\n", "decreases at index 1"),
    ("346 260\n10 400 2 1\n", "field 'x' has value 400 at index 0, outside the 346x260"),
    ("10 1 2 3\n", "field 'p' has value 3"),
    ("10 1 2\n20 1 2\n", "expected 4 columns"),
    ("10 1 2 1\n20 1 2\n", "same number of columns"),
    ("10 1 a 1\n", "non-numeric"),
    ("10 1.5 2 1\n", "non-integral"),
    ("t x t p\n1 2 3 4\n", "name t, x, y and p once"),
])
def test_bad_text(tmp_path, content, expect):
    path = tmp_path / "bad.txt"
    path.write_text(content)
    with pytest.raises(RecordingError, match=expect) as info:
        open(path, sensor_size=(346, 260)).events("events")
    assert str(path) in str(info.value)


def test_npy_structured_and_columns(tmp_path, stream):
    arr = np.zeros(len(stream), dtype=[("t", "<i8"), ("x", "<i2"), ("y", "<i2"), ("polarity", "i1")])
    arr["t"], arr["x"], arr["y"], arr["polarity"] = stream.t, stream.x, stream.y, np.where(stream.p == 1, 1, -1)
    before = arr.copy()
    np.save(tmp_path / "s.npy", arr)
    with open(tmp_path / "s.npy", sensor_size=(346, 260)) as rec:
        assert rec.t_unit == "us" and rec.events("events").equals(stream)
    np.testing.assert_array_equal(arr, before)
    cols = np.stack([stream.x, stream.y, stream.t * 1e-6, stream.p], axis=1)
    np.save(tmp_path / "c.npy", cols)
    with open(tmp_path / "c.npy", sensor_size=(346, 260), columns="xytp") as rec:
        assert rec.t_unit == "s" and rec.events("events").equals(stream)


def test_npz_stereo_round_trip(tmp_path, stereo):
    left, right = stereo
    write_npz(tmp_path / "s.npz", {"right": right, "left": left}, t_offset_us=123)
    with open(tmp_path / "s.npz") as rec:
        assert rec.cameras == ("right", "left") and rec.t_offset_us == 123
        assert rec.events("left").equals(left) and rec.events("right").equals(right)
        assert rec.events("left", 1000, 5000).equals(left.window(1000, 5000))
    np.savez(tmp_path / "plain.npz", x=left.x, y=left.y, t=left.t, p=left.p, width=346, height=260)
    with open(tmp_path / "plain.npz") as rec:
        assert rec.events("events").equals(left)


def test_bad_npy(tmp_path, stream):
    np.save(tmp_path / "a.npy", np.zeros((3, 3)))
    with pytest.raises(RecordingError, match=r"\[N, 4\]"):
        open(tmp_path / "a.npy")
    np.save(tmp_path / "b.npy", np.zeros(3, dtype=[("x", "i2"), ("y", "i2")]))
    with pytest.raises(RecordingError, match="lacks fields"):
        open(tmp_path / "b.npy")
    data = (tmp_path / "b.npy").read_bytes()
    (tmp_path / "c.npy").write_bytes(data[:-5])
    with pytest.raises(RecordingError, match="truncated|corrupted"):
        open(tmp_path / "c.npy")
    np.save(tmp_path / "d.npy", np.array([object()], dtype=object))
    with pytest.raises(RecordingError, match="not a readable|structured"):
        open(tmp_path / "d.npy")
    np.savez(tmp_path / "e.npz", a=np.arange(3))
    with pytest.raises(RecordingError, match="needs arrays"):
        open(tmp_path / "e.npz")
    with pytest.raises(RecordingError, match="t_unit"):
        write_text(tmp_path / "x.txt", stream, t_unit="h")


@pytest.mark.parametrize("flag_offsets, value, reason", [
    ((8, 10), 99, "compression method"),  # zipfile: NotImplementedError for an unknown compression method
    ((6, 8), 1, "encrypted"),  # zipfile: RuntimeError for an encrypted member
])
def test_npz_members_zipfile_cannot_read(tmp_path, stream, flag_offsets, value, reason):
    """The zip headers are fine but a member cannot be extracted: still a RecordingError naming the file."""
    path = tmp_path / "odd.npz"
    write_npz(path, {"events": stream})
    data = bytearray(path.read_bytes())
    local, central = flag_offsets  # the field's offset in the local and in the central directory headers
    data[local:local + 2] = struct.pack("<H", value)
    at = data.find(b"PK\x01\x02")
    while at >= 0:
        data[at + central:at + central + 2] = struct.pack("<H", value)
        at = data.find(b"PK\x01\x02", at + 4)
    path.write_bytes(bytes(data))
    with pytest.raises(RecordingError, match=f"odd.npz.*not a readable.*{reason}"):
        open(path)
