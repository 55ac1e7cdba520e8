"""DSEC h5: exact round trips, chunked writing, lazy windows, third-party layouts, typed errors."""

import h5py
import hdf5plugin
import numpy as np
import pytest

from hybridstereo import EventStream
from hybridstereo.io import RecordingError, SensorSizeWarning, open
from hybridstereo.io.h5 import H5EventWriter, read_h5, write_h5


def dsec_file(path, x, y, t_rel, p, t_offset, *, ms_to_idx=True, filters=None):
    """A file laid out by the DSEC spec with plain h5py (not our writer)."""
    filters = filters or {}
    with h5py.File(path, "w") as f:
        f.create_dataset("events/x", data=np.asarray(x, np.uint16), **filters)
        f.create_dataset("events/y", data=np.asarray(y, np.uint16), **filters)
        f.create_dataset("events/t", data=np.asarray(t_rel, np.uint32), **filters)
        f.create_dataset("events/p", data=np.asarray(p, np.uint8), **filters)
        if ms_to_idx:
            t_rel = np.asarray(t_rel, np.int64)
            m = np.arange(0, t_rel[-1] // 1000 + 2 if t_rel.size else 1)
            f.create_dataset("ms_to_idx", data=np.searchsorted(t_rel, m * 1000, side="left").astype(np.uint64))
        f.create_dataset("t_offset", data=np.int64(t_offset))


@pytest.mark.parametrize("compression", [None, "blosc", "zstd", "gzip", "lzf"])
def test_round_trip_exact(tmp_path, stream, compression):
    path = tmp_path / "events.h5"
    write_h5(path, stream, compression=compression)
    back = read_h5(path)
    assert back.equals(stream)
    with open(path) as rec:
        assert rec.format == "dsec-h5" and rec.cameras == ("events",)
        assert rec.sensor_size == (346, 260) and rec.t_offset_us == 0


def test_file_layout_matches_dsec(tmp_path, stream):
    path = tmp_path / "events.h5"
    write_h5(path, stream, t_offset_us=-5)
    with h5py.File(path, "r") as f:
        assert {k: f["events"][k].dtype for k in "xytp"} == {
            "x": np.uint16, "y": np.uint16, "t": np.uint32, "p": np.uint8}
        assert f["t_offset"].dtype == np.int64 and f["t_offset"][()] == -5
        t = f["events/t"][:].astype(np.int64)
        ms = f["ms_to_idx"][:]
        assert ms.dtype == np.uint64
        m = np.arange(ms.size)
        np.testing.assert_array_equal(ms, np.searchsorted(t, m * 1000, side="left"))
        assert ms[-1] == t.size and (ms.size - 1) * 1000 > t[-1]
        np.testing.assert_array_equal(t, stream.t + 5)


def test_chunked_writer_equals_one_shot(tmp_path, stream):
    a, b = tmp_path / "a.h5", tmp_path / "b.h5"
    write_h5(a, stream)
    with H5EventWriter(b, width=346, height=260, chunk_events=1000) as w:
        cuts = [0, 1, 1, 777, 5000, 5001, 19_999, 20_000]
        for i0, i1 in zip(cuts[:-1], cuts[1:]):
            w.append(stream[i0:i1])
        assert w.num_events == len(stream)
    assert read_h5(b).equals(stream)
    with h5py.File(a) as fa, h5py.File(b) as fb:
        np.testing.assert_array_equal(fa["ms_to_idx"][:], fb["ms_to_idx"][:])


def test_chunk_boundary_inside_one_millisecond(tmp_path):
    # split between events with the same ms (and the same t): ms_to_idx must stay right
    s = EventStream.from_arrays(x=[1, 2, 3, 4, 5], y=[0] * 5, t=[999, 1000, 1000, 1500, 4000], p=[0, 1, 0, 1, 1],
                                width=8, height=2)
    path = tmp_path / "e.h5"
    with H5EventWriter(path) as w:
        w.append(s[:2])
        w.append(s[2:4])
        w.append(s[4:])
    with h5py.File(path) as f:
        np.testing.assert_array_equal(f["ms_to_idx"][:], [0, 1, 4, 4, 4, 5])
    assert read_h5(path).equals(s)
    assert read_h5(path, 1000, 1001).equals(s[1:3])


def test_windows_equal_in_memory_slices(tmp_path, stream):
    path = tmp_path / "events.h5"
    write_h5(path, stream, chunk_events=512)
    rng = np.random.default_rng(3)
    with open(path) as rec:
        for _ in range(40):
            a = int(rng.integers(-1000, 210_000))
            b = a + int(rng.integers(0, 60_000))
            assert rec.events("events", a, b).equals(stream.window(a, b)), (a, b)
        assert rec.events("events", None, 5).equals(stream.window(-1, 5))
        assert rec.events("events", 150_000).equals(stream.window(150_000, 10**9))
        with pytest.raises(RecordingError, match="before its start"):
            rec.events("events", 10, 5)


def test_absolute_offset_kept(make_stream, tmp_path):
    t0 = 1_600_000_000_000_000
    s = make_stream(3000, t0=t0)
    path = tmp_path / "abs.h5"
    write_h5(path, s)
    with open(path) as rec:
        assert rec.t_offset_us == int(s.t[0])
        back = rec.events("events")
        np.testing.assert_array_equal(back.t + rec.t_offset_us, s.t)
        np.testing.assert_array_equal(back.x, s.x)


def test_third_party_dsec_file_reads_exactly(make_stream, tmp_path):
    s = make_stream(8000)
    t_offset = 48_000_123
    path = tmp_path / "events.h5"
    blosc = dict(hdf5plugin.Blosc(cname="zstd", clevel=5, shuffle=hdf5plugin.Blosc.SHUFFLE))
    dsec_file(path, s.x, s.y, s.t, s.p, t_offset, filters=blosc)
    with pytest.warns(SensorSizeWarning, match="max coordinate"):
        rec = open(path)
    assert rec.sensor_size == (346, 260) and rec.t_offset_us == t_offset
    assert rec.events("events").equals(s)
    assert rec.events("events", 20_000, 70_000).equals(s.window(20_000, 70_000))
    rec.close()
    with open(path, sensor_size=(400, 300)) as rec:
        assert rec.sensor_size == (400, 300)
        np.testing.assert_array_equal(rec.events("events").t, s.t)


def test_without_ms_to_idx_binary_search(tmp_path, stream):
    path = tmp_path / "events.h5"
    dsec_file(path, stream.x, stream.y, stream.t, stream.p, 0, ms_to_idx=False)
    with open(path, sensor_size=(346, 260)) as rec:
        assert rec.events("events", 12_345, 67_890).equals(stream.window(12_345, 67_890))


def test_left_right_from_folder_names(tmp_path, stereo):
    for side, s in zip(("left", "right"), stereo):
        (tmp_path / side).mkdir()
        write_h5(tmp_path / side / "events.h5", s)
    with open(tmp_path / "right" / "events.h5") as rec:
        assert rec.cameras == ("right",)


def test_sensor_size_conflict_and_bad_argument(tmp_path, stream):
    path = tmp_path / "e.h5"
    write_h5(path, stream)
    with pytest.raises(RecordingError, match="disagrees"):
        open(path, sensor_size=(640, 480))
    with pytest.raises(RecordingError, match="sensor_size"):
        open(path, sensor_size=(640,))


def test_writer_rejects_bad_input(tmp_path, stream):
    with pytest.raises(RecordingError, match="compression"):
        H5EventWriter(tmp_path / "a.h5", compression="bzip9")
    with H5EventWriter(tmp_path / "b.h5") as w:
        w.append(stream[100:200])
        with pytest.raises(RecordingError, match="time order"):
            w.append(stream[:10])
        with pytest.raises(RecordingError, match="differs"):
            w.append(EventStream.empty(10, 10))
    long = EventStream.from_arrays(x=[0, 0], y=[0, 0], t=[0, 2**32], p=[0, 1], width=2, height=2)
    with pytest.raises(RecordingError, match="uint32"):
        write_h5(tmp_path / "c.h5", long)
    assert not (tmp_path / "c.h5").exists() and not (tmp_path / "c.h5.partial").exists()


def test_empty_stream_round_trip(tmp_path):
    path = tmp_path / "e.h5"
    write_h5(path, EventStream.empty(346, 260))
    with open(path) as rec:
        assert len(rec.events("events")) == 0 and rec.sensor_size == (346, 260)
        assert rec.time_range_us() is None


def test_iter_windows_covers_stream(tmp_path, stream):
    path = tmp_path / "e.h5"
    write_h5(path, stream)
    with open(path) as rec:
        parts = list(rec.iter_windows("events", 7_000))
    assert EventStream.concatenate(parts).equals(stream)


def test_mvsec_layout(make_stream, tmp_path):
    left, right = make_stream(4000, seed=5), make_stream(3000, seed=6, t0=2000)
    t0_s = 1_506_117_000.0
    path = tmp_path / "outdoor_day1_data.hdf5"
    with h5py.File(path, "w") as f:
        for name, s in (("left", left), ("right", right)):
            arr = np.stack([s.x, s.y, t0_s + s.t * 1e-6, np.where(s.p == 1, 1.0, -1.0)], axis=1)
            f.create_dataset(f"davis/{name}/events", data=arr)
        f.create_dataset("davis/left/image_raw", data=np.full((2, 260, 346), 7, np.uint8))
        f.create_dataset("davis/left/image_raw_ts", data=np.array([t0_s + 0.01, t0_s + 0.02]))
    with open(path) as rec:
        assert rec.format == "mvsec-h5" and rec.cameras == ("left", "right")
        assert rec.t_offset_us == round(t0_s * 1e6) + int(left.t[0])
        for name, s in (("left", left), ("right", right)):
            back = rec.events(name)
            np.testing.assert_array_equal(back.t + rec.t_offset_us, s.t + round(t0_s * 1e6))
            np.testing.assert_array_equal(back.x, s.x)
            np.testing.assert_array_equal(back.y, s.y)
            np.testing.assert_array_equal(back.p, s.p)
        frames = rec.frames("left")
        assert [t + rec.t_offset_us for t, _ in frames] == [round(t0_s * 1e6) + 10_000, round(t0_s * 1e6) + 20_000]
        assert frames[0][1].shape == (260, 346) and rec.frames("right") == []


@pytest.mark.parametrize("damage", ["x_outside", "t_decreasing", "missing_p", "length_mismatch", "ms_corrupt",
                                    "not_hdf5", "truncated", "wrong_group", "float_t"])
def test_damaged_files_raise_typed_errors(tmp_path, stream, damage):
    path = tmp_path / "events.h5"
    x, y, t, p = (np.array(a) for a in (stream.x, stream.y, stream.t, stream.p))
    if damage == "x_outside":
        x[1234] = 400
        dsec_file(path, x, y, t, p, 0)
        with h5py.File(path, "a") as f:
            f.attrs["width"], f.attrs["height"] = 346, 260
        expect = "field 'x' has value 400 at index 1234"
    elif damage == "t_decreasing":
        t[500] = t[499] + 1
        t[501] = t[499]
        dsec_file(path, x, y, t, p, 0)
        expect = "decreases at index 501"
    elif damage == "missing_p":
        dsec_file(path, x, y, t, p, 0)
        with h5py.File(path, "a") as f:
            del f["events/p"]
        expect = "missing dataset /events/p"
    elif damage == "length_mismatch":
        dsec_file(path, x, y[:-1].tolist() + [0], t, p, 0)
        with h5py.File(path, "a") as f:
            del f["events/y"]
            f["events/y"] = y[:-3]
        expect = "/events/y has"
    elif damage == "ms_corrupt":
        dsec_file(path, x, y, t, p, 0)
        with h5py.File(path, "a") as f:
            f["ms_to_idx"][10] = 0
        expect = "ms_to_idx decreases"
    elif damage == "not_hdf5":
        path.write_bytes(b"hello world, definitely not hdf5\n" * 10)
        expect = "content is text|not an HDF5"
    elif damage == "truncated":
        write_h5(path, stream, compression=None)
        data = path.read_bytes()
        path.write_bytes(data[: len(data) // 2])
        expect = "truncated|corrupted"
    elif damage == "wrong_group":
        with h5py.File(path, "w") as f:
            f["foo"] = np.arange(3)
        expect = "neither DSEC"
    else:
        with h5py.File(path, "w") as f:
            for k, v in (("x", x), ("y", y), ("t", t.astype(float)), ("p", p)):
                f[f"events/{k}"] = v
        expect = "expected integers"
    with pytest.raises(RecordingError, match=expect) as info:
        with open(path, sensor_size=(346, 260)) as rec:
            rec.events(rec.cameras[0])
    assert str(path) in str(info.value)


def test_sensor_size_from_dsec_sequence_calibration(tmp_path, make_stream):
    # a DSEC download: events/left/events.h5 without size attributes, size in calibration/cam_to_cam.yaml
    s = make_stream(500, width=640, height=480)
    seq = tmp_path / "zurich_city_00_a"
    (seq / "events" / "left").mkdir(parents=True)
    (seq / "calibration").mkdir()
    dsec_file(seq / "events" / "left" / "events.h5", s.x, s.y, s.t, s.p, 0)
    (seq / "calibration" / "cam_to_cam.yaml").write_text(
        "intrinsics:\n  cam0:\n    resolution: [640, 480]\n    camera_matrix: [1, 1, 1, 1]\n")
    with open(seq / "events" / "left" / "events.h5") as rec:  # no SensorSizeWarning
        assert rec.cameras == ("left",) and rec.sensor_size == (640, 480)
        assert rec.events("left").equals(s)
