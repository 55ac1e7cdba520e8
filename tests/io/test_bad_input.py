"""Issue 14 readers: damaged or hostile files raise RecordingError naming the file and field, never drop
events silently, never wrap times and never allocate what a header merely claims."""

import os
import subprocess
import sys
import zipfile

import h5py
import numpy as np
import pytest

from hybridstereo import EventStream
from hybridstereo.io import RecordingError, open
from hybridstereo.io.dataset import SequenceWriter, open_sequence

from ..conftest import PEAK_KIB

SMALL = EventStream.from_arrays(x=[1, 2, 3], y=[1, 2, 3], t=[0, 5, 9], p=[0, 1, 1], width=10, height=10)


def small_sequence(path):
    with SequenceWriter(path, width=10, height=10, compression=None) as w:
        w.append_events("left", SMALL)
        w.append_events("right", SMALL)
        w.add_disparity(5, np.full((10, 10), 2.0, np.float32))
    return path


def h5_events(path, t, *, t_dtype=np.int64, ms_to_idx=None):
    n = len(t)
    with h5py.File(path, "w") as f:
        f["events/x"] = np.zeros(n, np.uint16)
        f["events/y"] = np.zeros(n, np.uint16)
        f["events/t"] = np.asarray(t, t_dtype)
        f["events/p"] = np.zeros(n, np.uint8)
        if ms_to_idx is not None:
            f.create_dataset("ms_to_idx", shape=(ms_to_idx,), dtype=np.uint64, chunks=(1 << 14,), compression="gzip")
        f.attrs["width"], f.attrs["height"] = 10, 10
    return path


def npz(path, **arrays):
    base = {"x": SMALL.x, "y": SMALL.y, "t": SMALL.t, "p": SMALL.p, "width": np.int64(10), "height": np.int64(10)}
    np.savez(path, **{**base, **arrays})
    return path


def test_timestamps_with_a_non_ascii_byte(tmp_path):
    seq = small_sequence(tmp_path / "seq")
    (seq / "disparity" / "timestamps.txt").write_bytes(b"5\n\xff7\n")
    with pytest.raises(RecordingError, match=r"timestamps.txt: line 2 has a non-ASCII byte \(0xff\)"):
        open_sequence(seq)


@pytest.mark.parametrize("what", ["folder", "loop", "dangling"])
@pytest.mark.parametrize("target", ["disparity/timestamps.txt", "events/left/events.h5"])
def test_something_else_in_place_of_a_file(tmp_path, what, target):
    seq = small_sequence(tmp_path / "seq")
    p = seq / target
    p.unlink()
    if what == "folder":
        p.mkdir()
    elif what == "loop":
        os.symlink(p.name, p)
    else:
        os.symlink("nowhere", p)
    with pytest.raises(RecordingError, match=f"{p.name}: expected a file, found"):
        open(seq)


def test_h5_negative_t_is_an_error_not_dropped(tmp_path):
    path = h5_events(tmp_path / "e.h5", np.arange(-1, 199))
    with pytest.raises(RecordingError, match=r"/events/t\[0\] = -1 is negative"):
        open(path)


def test_h5_int64_times_beyond_uint32_are_all_read(tmp_path):
    t = np.array([0, 5, 2**33, 2**33 + 1])
    with open(h5_events(tmp_path / "e.h5", t)) as rec:
        np.testing.assert_array_equal(rec.events("events").t, t)


def test_h5_uint64_t_beyond_int64_is_an_error(tmp_path):
    path = h5_events(tmp_path / "e.h5", [0, 2**63 + 5], t_dtype=np.uint64)
    with pytest.raises(RecordingError, match="last event t = 9223372036854775813"):
        open(path)


def test_h5_huge_ms_to_idx_is_refused_before_reading(tmp_path):
    path = h5_events(tmp_path / "e.h5", np.arange(200), ms_to_idx=2_000_000_000)
    assert path.stat().st_size < 20_000
    with pytest.raises(RecordingError, match="ms_to_idx declares 2000000000 entries"):
        open(path)


def test_h5_dataset_larger_than_its_stored_bytes(tmp_path):
    path = tmp_path / "e.h5"
    with h5py.File(path, "w") as f:
        for k, dt in (("x", np.uint16), ("y", np.uint16), ("t", np.uint32), ("p", np.uint8)):
            f.create_dataset(f"events/{k}", shape=(2_000_000_000,), dtype=dt, chunks=(1 << 16,), compression="gzip")
            f[f"events/{k}"][:3] = 0
    with pytest.raises(RecordingError, match="/events/x declares shape"):
        open(path)


def _npy_claiming(path, count):
    np.save(path, np.zeros(10, dtype=[("x", "<u2"), ("y", "<u2"), ("t", "<i8"), ("p", "u1")]))
    data = path.read_bytes()
    path.write_bytes(data.replace(b"(10,)", f"({count},)".encode()))
    return path


@pytest.mark.parametrize("count", [600_000_000, 2**40])
def test_npy_header_claiming_more_than_stored(tmp_path, count):
    path = _npy_claiming(tmp_path / "e.npy", count)
    with pytest.raises(RecordingError, match=f"e.npy: declares an array of shape \\({count},\\)"):
        open(path)


def test_npz_member_claiming_more_than_stored(tmp_path):
    member = _npy_claiming(tmp_path / "t.npy", 600_000_000)
    path = npz(tmp_path / "e.npz")
    with zipfile.ZipFile(path, "a") as z:
        z.write(member, "t_extra.npy")
    with pytest.raises(RecordingError, match="member 't_extra.npy' declares an array of shape"):
        open(path)


@pytest.mark.parametrize("key, value", [
    ("t_offset_us", np.array("abc")), ("t_offset_us", np.array("10")), ("t_offset_us", np.float64(1.5)),
    ("t_offset_us", np.uint64(2**64 - 1)), ("t_offset_us", np.array([1, 2])),
    ("width", np.array("abc")), ("width", np.float64(346.7)), ("width", np.int64(0)), ("height", np.int64(70_000)),
])
def test_npz_scalar_fields_of_the_wrong_type_or_range(tmp_path, key, value):
    with pytest.raises(RecordingError, match=f"e.npz: array '{key}'"):
        open(npz(tmp_path / "e.npz", **{key: value}))


def test_npz_offset_overflowing_absolute_time(tmp_path):
    with pytest.raises(RecordingError, match="plus t_offset_us = 9223372036854775806 µs does not fit"):
        open(npz(tmp_path / "e.npz", t_offset_us=np.int64(2**63 - 2)))


def test_uint64_times_never_wrap(tmp_path):
    t = np.array([2**63, 2**63 + 5000, 2**63 + 9000], np.uint64)
    with pytest.raises(RecordingError, match="field 't' has value 9223372036854775808 us at index 0"):
        open(npz(tmp_path / "e.npz", t=t), t_unit="us")
    with open(npz(tmp_path / "f.npz", t=t)) as rec:  # detected as nanoseconds: exact after division
        np.testing.assert_array_equal(rec.events("events").t, t // 1000)


def test_claimed_sizes_do_not_allocate(tmp_path):
    """Opening the hostile files above stays far below 1 GB peak memory (each in a fresh process)."""
    files = [_npy_claiming(tmp_path / "a.npy", 2**40), h5_events(tmp_path / "b.h5", np.arange(200), ms_to_idx=2**40)]
    code = ("import sys, hybridstereo.io as io\n"
            "try:\n    io.open(sys.argv[1])\nexcept io.RecordingError:\n    pass\n"
            + PEAK_KIB)
    for f in files:
        out = subprocess.run([sys.executable, "-c", code, str(f)], capture_output=True, text=True, timeout=60)
        assert out.returncode == 0, out.stderr
        assert int(out.stdout.split()[-1]) * 1024 < 1 << 30


def test_bag_times_beyond_ros_time_are_refused(tmp_path):
    from hybridstereo.io.rosbag import write_bag

    with pytest.raises(RecordingError, match="beyond ROS1 time"):
        write_bag(tmp_path / "a.bag", {"/e": SMALL}, t_offset_us=2**62)
    with pytest.raises(RecordingError, match="beyond ROS2 time"):
        write_bag(tmp_path / "b", {"/e": SMALL}, t_offset_us=2**31 * 1_000_000, ros="ros2")
    assert sorted(p.name for p in tmp_path.iterdir()) == []


def test_aedat4_times_that_would_wrap_or_be_dropped(tmp_path):
    from hybridstereo.io.aedat4 import write_aedat4

    with pytest.raises(RecordingError, match="AEDAT4 needs 0 <= t <= 9223372036854775807"):
        write_aedat4(tmp_path / "a.aedat4", {"L": SMALL}, t_offset_us=2**63 - 5)
    write_aedat4(tmp_path / "b.aedat4", {"L": SMALL}, t_offset_us=2**62)  # valid int64, beyond what reads cover
    with pytest.raises(RecordingError, match="outside \\[0, 4611686018427387904\\)"):
        open(tmp_path / "b.aedat4")


def test_paper_sample_files_follow_the_overwrite_rule(tmp_path):
    from hybridstereo.io.paper import write_paper_sample

    write_paper_sample(tmp_path, "0", SMALL, SMALL, depth=np.ones((10, 10), np.float32))
    with pytest.raises(RecordingError, match="0.npy: already exists"):
        write_paper_sample(tmp_path, "0", SMALL, SMALL)
    write_paper_sample(tmp_path, "0", SMALL, SMALL, overwrite=True)
    assert not [p for p in tmp_path.rglob("*") if ".partial-" in p.name]


def test_mvsec_events_larger_than_their_stored_bytes(tmp_path):
    path = tmp_path / "m.hdf5"
    with h5py.File(path, "w") as f:
        d = f.create_dataset("davis/left/events", shape=(10**9, 4), dtype=np.float64, chunks=(1024, 4),
                             compression="gzip")
        d[:3] = [[1, 1, 0.1, 1], [2, 2, 0.2, -1], [3, 3, 0.3, 1]]
    with pytest.raises(RecordingError, match="/davis/left/events declares shape \\(1000000000, 4\\)"):
        open(path)


def test_paper_npy_claiming_more_than_stored(tmp_path):
    from hybridstereo.io.paper import read_paper_disparity, read_paper_events

    path = _npy_claiming(tmp_path / "e.npy", 2**40)
    with pytest.raises(RecordingError, match="e.npy: declares an array of shape"):
        read_paper_events(path)
    np.save(tmp_path / "d.npy", np.ones((10, 10), np.float32))
    data = (tmp_path / "d.npy").read_bytes().replace(b"(10, 10)", b"(10**9, 10)".replace(b"10**9", b"1000000000"))
    (tmp_path / "d.npy").write_bytes(data)
    with pytest.raises(RecordingError, match="d.npy: declares an array of shape \\(1000000000, 10\\)"):
        read_paper_disparity(tmp_path / "d.npy")
