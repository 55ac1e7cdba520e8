"""AEDAT4: exact round trips (faery and dv backends), files written by dv-processing itself, errors."""

import gc

import dv_processing as dv
import numpy as np
import pytest

from hybridstereo import EventStream
from hybridstereo.io import RecordingError, open
from hybridstereo.io.aedat4 import TRIGGER_DTYPE, TRIGGER_TYPES, Aedat4Writer, inspect_aedat4, write_aedat4

T0 = 1_700_000_000_000_000


def dv_stereo_file(path, left, right, *, frames=(), triggers=(), resolution=(346, 260)):
    """A stereo file written with dv-processing's own StereoCameraWriter (DAVIS config)."""
    def write():
        lcfg = dv.io.MonoCameraWriter.DAVISConfig("DAVIS346_LEFT", resolution)
        rcfg = dv.io.MonoCameraWriter.DAVISConfig("DAVIS346_RIGHT", resolution)
        writer = dv.io.StereoCameraWriter(str(path), lcfg, rcfg)
        for side, s in ((writer.left, left), (writer.right, right)):
            store = dv.EventStore()
            for t, x, y, p in zip((s.t + T0).tolist(), s.x.tolist(), s.y.tolist(), (s.p == 1).tolist()):
                store.push_back(t, x, y, p)
            side.writeEvents(store)
            for t, img in frames:
                side.writeFrame(dv.Frame(T0 + t, img))
            for t, kind in triggers:
                side.writeTrigger(dv.Trigger(T0 + t, dv.TriggerType(kind)))
    write()
    gc.collect()


def test_dv_written_stereo_reads_exactly(tmp_path, make_stream):
    left, right = make_stream(3000, seed=1, t0=40), make_stream(2500, seed=2, t0=10)
    img = np.arange(260 * 346, dtype=np.uint32).reshape(260, 346).astype(np.uint8)
    path = tmp_path / "stereo.aedat4"
    dv_stereo_file(path, left, right, frames=[(700, img), (34_000, img[::-1].copy())],
                   triggers=[(5, 1), (90_000, 2)])
    with open(path) as rec:
        assert rec.format == "aedat4" and rec.cameras == ("DAVIS346_LEFT", "DAVIS346_RIGHT")
        assert rec.sensor_size == (346, 260)
        base = rec.t_offset_us
        assert base == T0 + 5  # earliest timestamp in the file (the first trigger)
        for name, s in (("left", left), ("right", right), ("DAVIS346_RIGHT", right)):
            back = rec.events(name)
            np.testing.assert_array_equal(back.t + base, s.t + T0)
            np.testing.assert_array_equal(back.x, s.x)
            np.testing.assert_array_equal(back.y, s.y)
            np.testing.assert_array_equal(back.p, s.p)
        w = rec.events("right", 20_000 + T0 - base, 80_000 + T0 - base)
        np.testing.assert_array_equal(w.t + base, right.window(20_000, 80_000).t + T0)
        frames = rec.frames("left")
        assert [t + base for t, _ in frames] == [T0 + 700, T0 + 34_000]
        np.testing.assert_array_equal(frames[0][1], img)
        np.testing.assert_array_equal(frames[1][1], img[::-1])
        trig = rec.triggers("right")
        assert trig.dtype == TRIGGER_DTYPE
        np.testing.assert_array_equal(trig["t"] + base, [T0 + 5, T0 + 90_000])
        np.testing.assert_array_equal(trig["type"], [TRIGGER_TYPES["EXTERNAL_SIGNAL_RISING_EDGE"],
                                                     TRIGGER_TYPES["EXTERNAL_SIGNAL_FALLING_EDGE"]])


@pytest.mark.parametrize("backend", ["faery", "dv"])
def test_round_trip_exact(tmp_path, make_stream, backend):
    left, right = make_stream(4000, seed=3), make_stream(3000, seed=4, t0=77)
    trig = np.array([(100, 1), (100, 2), (150_000, 3)], dtype=TRIGGER_DTYPE)
    frames = {"DAVIS346_LEFT": [(1000, np.full((260, 346), 9, np.uint8))]} if backend == "dv" else None
    path = tmp_path / "out.aedat4"
    write_aedat4(path, {"DAVIS346_LEFT": left, "DAVIS346_RIGHT": right}, triggers={"DAVIS346_RIGHT": trig},
                 frames=frames, t_offset_us=T0, backend=backend)
    assert [p.name for p in tmp_path.iterdir()] == ["out.aedat4"]
    with open(path) as rec:
        assert rec.t_offset_us == T0  # restored from tsOffset
        assert rec.events("left").equals(left) and rec.events("right").equals(right)
        np.testing.assert_array_equal(rec.triggers("DAVIS346_RIGHT"), trig)
        assert len(rec.triggers("left")) == 0
        if backend == "dv":
            (t, img), = rec.frames("left")
            assert t == 1000 and img.dtype == np.uint8 and (img == 9).all()
        else:
            assert rec.frames("left") == []


def test_chunked_faery_windows(tmp_path, make_stream):
    s = make_stream(30_000, duration_us=500_000)
    path = tmp_path / "mono.aedat4"
    with Aedat4Writer(path, {"DVXplorer": (346, 260)}, packet_events=700) as w:
        for a in range(0, len(s), 4321):
            w.append_events("DVXplorer", s[a:a + 4321])
    with open(path) as rec:
        assert rec.cameras == ("DVXplorer",) and rec.t_offset_us == 0
        assert rec.events("DVXplorer").equals(s)
        rng = np.random.default_rng(0)
        for _ in range(20):
            a = int(rng.integers(0, 500_000))
            b = a + int(rng.integers(0, 60_000))
            assert rec.events("DVXplorer", a, b).equals(s.window(a, b))
        with pytest.raises(RecordingError, match="no camera named 'left'"):
            rec.events("left")


def test_left_right_for_serial_names(tmp_path, make_stream):
    a, b = make_stream(300, seed=1), make_stream(200, seed=2)
    path = tmp_path / "serials.aedat4"
    write_aedat4(path, {"DAVIS346_00000499": a, "DAVIS346_00000501": b})
    with open(path) as rec, pytest.raises(RecordingError, match="no camera named 'left'"):
        rec.events("left")
    with open(path, left="DAVIS346_00000501", right="DAVIS346_00000499") as rec:
        assert rec.events("left").equals(b) and rec.events("right").equals(a)
    with pytest.raises(RecordingError, match="no camera named 'DAVIS'"):
        open(path, left="DAVIS")


def test_faery_own_encoder_file(tmp_path, make_stream):
    import faery

    s = make_stream(2000, seed=9)
    arr = np.zeros(len(s), dtype=faery.EVENTS_DTYPE)
    arr["t"], arr["x"], arr["y"], arr["p"] = s.t + T0, s.x, s.y, s.p == 1
    path = tmp_path / "faery.aedat4"
    faery.events_stream_from_array(arr, dimensions=(346, 260)).to_file(path)
    with open(path) as rec:
        assert rec.sensor_size == (346, 260)
        back = rec.events(rec.cameras[0])
        np.testing.assert_array_equal(back.t + rec.t_offset_us, s.t + T0)
        np.testing.assert_array_equal(back.x, s.x)
        np.testing.assert_array_equal(back.p, s.p)


def test_writer_rejects_bad_input(tmp_path, make_stream):
    s = make_stream(10)
    with pytest.raises(RecordingError, match=".aedat4"):
        Aedat4Writer(tmp_path / "x.aedat", {"A": (346, 260)})
    with pytest.raises(RecordingError, match="frames"):
        Aedat4Writer(tmp_path / "x.aedat4", {"A": (346, 260)}, frames=True, backend="faery")
    with pytest.raises(RecordingError, match="at most two"):
        Aedat4Writer(tmp_path / "x.aedat4", {"A": (1, 1), "B": (1, 1), "C": (1, 1)}, backend="dv")
    with pytest.raises(RecordingError, match="t_offset_us"):
        Aedat4Writer(tmp_path / "x.aedat4", {"A": (346, 260)}, t_offset_us=-1)
    with pytest.raises(RecordingError, match="time order"):
        with Aedat4Writer(tmp_path / "x.aedat4", {"A": (346, 260)}) as w:
            w.append_events("A", s[5:])
            w.append_events("A", s[:5])
    assert list(tmp_path.iterdir()) == []  # the partial file is removed
    with Aedat4Writer(tmp_path / "y.aedat4", {"A": (346, 260)}, triggers=True) as w:
        with pytest.raises(RecordingError, match="unknown camera"):
            w.append_events("B", s)
        with pytest.raises(RecordingError, match="differs"):
            w.append_events("A", EventStream.empty(3, 3))
        with pytest.raises(RecordingError, match="TriggerType"):
            w.add_triggers("A", np.array([1]), np.array([42]))
        with pytest.raises(RecordingError, match="frames=False"):
            w.add_frame("A", 0, np.zeros((260, 346), np.uint8))


def test_damaged_files(tmp_path, make_stream):
    s = make_stream(20_000)
    good = tmp_path / "good.aedat4"
    write_aedat4(good, {"A": s})
    data = good.read_bytes()
    cases = {
        "short.aedat4": (data[:200], "header size 692 does not fit the 200-byte file"),
        "half.aedat4": (data[: len(data) // 2], "truncated|corrupted"),
        "magic.aedat4": (b"#!AER-DAT3.1\r\n" + data[14:], "content|unrecognised"),
        "labelled.h5": (data, "extension '.h5' says h5 but the content is aedat4"),
    }
    for name, (content, expect) in cases.items():
        p = tmp_path / name
        p.write_bytes(content)
        with pytest.raises(RecordingError, match=expect) as info:
            with open(p) as rec:
                rec.events(rec.cameras[0])
        assert str(p) in str(info.value)


def test_coordinates_outside_declared_sensor(tmp_path, make_stream):
    left = make_stream(500, seed=1)
    path = tmp_path / "small.aedat4"
    dv_stereo_file(path, left, left, resolution=(200, 100))
    with pytest.raises(RecordingError, match="x=345.*width=200|outside the 200x100 sensor"):
        with open(path) as rec:  # faery's packet check at open already sees it
            rec.events("left")


def test_inspect_lists_streams(tmp_path, make_stream):
    path = tmp_path / "s.aedat4"
    write_aedat4(path, {"L": make_stream(100)}, triggers={"L": np.zeros(1, TRIGGER_DTYPE)})
    info = inspect_aedat4(path)
    assert [(s.kind, s.source, s.size, s.count) for s in info] == [("events", "L", (346, 260), 100),
                                                                   ("triggers", "L", None, 1)]
