"""Streams read from every format hand their fields to torch without copies; the old packed record,
numeric text parsing and HDF5 detection (issue 18)."""

import numpy as np
import pytest
import torch

from hybridstereo.events import EVENT_DTYPE, PACKED_EVENT_DTYPE
from hybridstereo.io import OUTPUT_FORMATS, RecordingError, convert, detect_format, open
from hybridstereo.io.h5 import write_h5
from hybridstereo.io.paper import read_paper_events, write_paper_sample
from hybridstereo.io.text import write_npz

pytestmark = pytest.mark.filterwarnings("ignore:The given NumPy array is not writable:UserWarning")

_SUFFIX = {"h5": ".h5", "sequence": "", "aedat4": ".aedat4", "ros1": ".bag", "ros2": "_ros2", "npz": ".npz",
           "text": ".txt"}


def _assert_zero_copy(stream):
    assert stream.events.dtype == EVENT_DTYPE
    for name in "txyp":
        field = getattr(stream, name)
        tensor = torch.from_numpy(field)
        assert tensor.data_ptr() == field.ctypes.data and tensor.tolist() == field.tolist()


@pytest.mark.parametrize("fmt", OUTPUT_FORMATS)
def test_every_format_reads_into_the_aligned_record(tmp_path, stereo, fmt):
    left, right = stereo
    src = tmp_path / "in.npz"
    write_npz(src, {"left": left, "right": right})
    dst = tmp_path / f"out{_SUFFIX[fmt]}"
    convert(src, dst, format=fmt, cameras=["left"] if fmt in ("h5", "text") else None)  # one-camera formats
    with open(dst, sensor_size=(346, 260) if fmt == "text" else None) as rec:
        for camera in rec.cameras:
            stream = rec.events(camera)
            assert len(stream) in (len(left), len(right))
            _assert_zero_copy(stream)
            _assert_zero_copy(rec.events(camera, 1000, 50_000))  # a window too


def test_paper_npy_and_numpy_files(tmp_path, stereo):
    left, right = stereo
    write_paper_sample(tmp_path, "000", left, right)
    paper = read_paper_events(tmp_path / "left_event_npys_corrected" / "000.npy")
    assert paper.equals(left)
    _assert_zero_copy(paper)


def test_npy_of_the_old_packed_layout_still_reads(tmp_path, stream):
    old = np.empty(len(stream), dtype=PACKED_EVENT_DTYPE)  # what np.save(stream.events) wrote before
    for k in "xytp":
        old[k] = stream.events[k]
    np.save(tmp_path / "old.npy", old)
    with open(tmp_path / "old.npy", sensor_size=(346, 260)) as rec:
        back = rec.events("events")
    assert back.equals(stream)
    _assert_zero_copy(back)
    np.save(tmp_path / "new.npy", stream.events)  # and the new record round-trips
    with open(tmp_path / "new.npy", sensor_size=(346, 260)) as rec:
        assert rec.events("events").equals(stream)


def test_dv_processing_field_names_in_npy(tmp_path, stream):
    dv = np.zeros(len(stream), dtype={"names": ["timestamp", "x", "y", "polarity"],
                                      "formats": ["<i8", "<i2", "<i2", "i1"], "offsets": [0, 8, 10, 12],
                                      "itemsize": 16})
    dv["timestamp"], dv["x"], dv["y"], dv["polarity"] = stream.t, stream.x, stream.y, stream.p
    np.save(tmp_path / "dv.npy", dv)
    with open(tmp_path / "dv.npy", sensor_size=(346, 260)) as rec:
        assert rec.events("events").equals(stream)
    both = np.zeros(3, [("t", "<i8"), ("timestamp", "<i8"), ("x", "<u2"), ("y", "<u2"), ("p", "u1")])
    np.save(tmp_path / "both.npy", both)
    with pytest.raises(RecordingError, match="'t' and 'timestamp' both name 't'"):
        open(tmp_path / "both.npy", sensor_size=(346, 260))


@pytest.mark.parametrize("content, t, x, unit", [
    ("5 1 2 1\n7 3 4 0\n", [5, 7], [1, 3], "us"),                       # all integers: one exact int64 pass
    ("5 1.0 2 1\n7 3.0 4 0\n", [5, 7], [1, 3], "us"),                   # integral floats in x, t stays int64
    ("0.5 1 2 1\n0.75 3 4 0\n", [500_000, 750_000], [1, 3], "s"),      # a decimal point: seconds
    ("5;1;2;1\n# a comment\n7;3;4;0 % trailing\n", [5, 7], [1, 3], "us"),  # ';' separators, comments
    ("9007199254740993 1 2 1\n9007199254740995 3 4 0\n", [9007199254740993, 9007199254740995], [1, 3], "us"),
])
def test_text_numbers_are_parsed_as_numbers(tmp_path, content, t, x, unit):
    path = tmp_path / "e.txt"
    path.write_text(content)
    with open(path, sensor_size=(8, 8)) as rec:
        ev = rec.events("events")
        assert rec.t_unit == unit and ev.t.tolist() == t and ev.x.tolist() == x  # 2^53 + 1 stays exact


def test_hdf5_is_detected_by_h5py_also_after_a_user_block(tmp_path, stream):
    import h5py

    plain = tmp_path / "plain.h5"
    write_h5(plain, stream)
    blocked = tmp_path / "blocked.bin"
    with h5py.File(blocked, "w", userblock_size=1024) as f:
        f["x"] = np.arange(3)
    assert detect_format(plain) == "h5" and detect_format(blocked) == "h5"
    fake = tmp_path / "fake.h5"
    fake.write_bytes(b"\x00" * 4096)
    with pytest.raises(RecordingError, match="fake.h5"):
        open(fake)
