"""Sequence folder (DESIGN §3): writer/reader round trip, atomic writes, samples, DSEC conventions."""

import json

import numpy as np
import pytest

from hybridstereo import EventStream
from hybridstereo.geometry import StereoCalibration
from hybridstereo.io import RecordingError, open
from hybridstereo.io.dataset import SequenceWriter, open_sequence, read_disparity_png, write_disparity_png


def disparity_map(seed):
    rng = np.random.default_rng(seed)
    d = (rng.integers(1, 192 * 256, (260, 346)) / 256.0).astype(np.float32)  # exact multiples of 1/256
    d[rng.random((260, 346)) < 0.3] = np.nan
    return d


def write_sequence(path, left, right, *, labels=(50_000, 100_000, 150_000), frames=True, chunk=3000, **kw):
    calib = StereoCalibration.ideal(346, 260, focal_px=340.608, baseline_m=0.059428)
    disp = {t: disparity_map(t) for t in labels}
    imgs = [(t, np.full((260, 346), k, np.uint8)) for k, t in enumerate((10_000, 43_333, 76_666))]
    with SequenceWriter(path, width=346, height=260, **kw) as w:
        for a in range(0, max(len(left), len(right)), chunk):
            w.append_events("left", left[a:a + chunk])
            w.append_events("right", right[a:a + chunk])
        for t, d in disp.items():
            w.add_disparity(t, d)
        if frames:
            for t, img in imgs:
                w.add_frame("left", t, img)
        w.set_calibration(calib)
        w.set_meta({"light": "dark", "f_mod_hz": 60.0, "seed": 7})
    return calib, disp, imgs


def test_round_trip_exact(tmp_path, stereo):
    left, right = stereo
    seq_dir = tmp_path / "train" / "seq0"
    calib, disp, imgs = write_sequence(seq_dir, left, right)
    assert sorted(p.name for p in (tmp_path / "train").iterdir()) == ["seq0"]  # no temp folder left
    for rel in ("events/left/events.h5", "events/right/events.h5", "disparity/timestamps.txt",
                "disparity/event/000000.png", "disparity/event/000002.png", "images/left/000000.png",
                "images/left/timestamps.txt", "calibration/cam_to_cam.yaml", "meta.json"):
        assert (seq_dir / rel).is_file(), rel
    seq = open_sequence(seq_dir)
    assert seq.cameras == ("left", "right") and seq.sensor_size == (346, 260) and seq.t_offset_us == 0
    assert seq.events("left").equals(left) and seq.events("right").equals(right)
    np.testing.assert_array_equal(seq.label_times_us, list(disp))
    assert seq.label_times_us.dtype == np.int64 and len(seq) == 3
    for i, d in enumerate(disp.values()):
        back = seq.disparity(i)
        assert back.dtype == np.float32
        np.testing.assert_array_equal(back, d)  # NaN positions equal too
    frames = seq.frames("left")
    assert [t for t, _ in frames] == [t for t, _ in imgs]
    for (_, a), (_, b) in zip(frames, imgs):
        np.testing.assert_array_equal(a, b)
    assert seq.frames("right") == []
    assert seq.meta["light"] == "dark" and seq.meta["width"] == 346
    assert seq.calibration.allclose(calib)
    seq.close()
    with open(seq_dir) as rec:  # hybridstereo.io.open takes the folder too
        assert rec.format == "sequence" and rec.events("right", 1000, 2000).equals(right.window(1000, 2000))


def test_samples_windows(tmp_path, stereo):
    left, right = stereo
    seq_dir = tmp_path / "seq"
    write_sequence(seq_dir, left, right)
    with open_sequence(seq_dir) as seq:
        samples = list(seq.samples(20_000))
        assert [s["index"] for s in samples] == [0, 1, 2]
        for s in samples:
            t = s["t_us"]
            assert s["left"].equals(left.window(t - 20_000, t))
            assert s["right"].equals(right.window(t - 20_000, t))
            np.testing.assert_array_equal(s["disparity"], seq.disparity(s["index"]))
        s = next(seq.samples(10_000, num_bins=3))
        assert len(s["left"]) == 3
        for k, b in enumerate(s["left"]):
            end = 50_000 - (2 - k) * 10_000
            assert b.equals(left.window(end - 10_000, end))
        with pytest.raises(RecordingError, match="window_us"):
            next(seq.samples(0))


def test_absolute_time_base_shared(tmp_path, make_stream):
    t0 = 1_700_000_000_000_000
    left, right = make_stream(3000, t0=t0 + 50, seed=1), make_stream(3000, t0=t0 + 10, seed=2)
    seq_dir = tmp_path / "seq"
    with SequenceWriter(seq_dir, width=346, height=260, t_offset_us=t0) as w:
        w.append_events("left", left)
        w.append_events("right", right)
        w.add_disparity(t0 + 100_000, disparity_map(0))
    # DSEC keeps absolute times in timestamps.txt
    assert (seq_dir / "disparity" / "timestamps.txt").read_text() == f"{t0 + 100_000}\n"
    with open_sequence(seq_dir) as seq:
        assert seq.t_offset_us == t0
        np.testing.assert_array_equal(seq.events("left").t + t0, left.t)
        np.testing.assert_array_equal(seq.events("right").t + t0, right.t)
        np.testing.assert_array_equal(seq.label_times_us, [100_000])


def test_exception_leaves_nothing(tmp_path, stereo):
    left, _ = stereo
    with pytest.raises(ZeroDivisionError):
        with SequenceWriter(tmp_path / "seq", width=346, height=260) as w:
            w.append_events("left", left)
            1 / 0
    assert list(tmp_path.iterdir()) == []


def test_existing_folder_needs_overwrite(tmp_path, stereo):
    left, right = stereo
    write_sequence(tmp_path / "seq", left, right, frames=False)
    with pytest.raises(RecordingError, match="already exists"):
        SequenceWriter(tmp_path / "seq", width=346, height=260)
    write_sequence(tmp_path / "seq", right[:100], left[:50], frames=False, overwrite=True)
    with open_sequence(tmp_path / "seq") as seq:
        assert seq.events("left").equals(right[:100])
    assert [p.name for p in tmp_path.iterdir()] == ["seq"]


def test_writer_rejects_bad_input(tmp_path, stereo):
    left, _ = stereo
    with SequenceWriter(tmp_path / "seq", width=346, height=260) as w:
        with pytest.raises(RecordingError, match="camera must be"):
            w.append_events("middle", left)
        with pytest.raises(RecordingError, match="sensor"):
            w.append_events("left", EventStream.empty(10, 10))
        with pytest.raises(RecordingError, match="shape"):
            w.add_disparity(0, np.zeros((10, 10), np.float32))
        with pytest.raises(RecordingError, match="outside"):
            w.add_disparity(0, np.full((260, 346), -1.0, np.float32))
        w.add_disparity(10, np.zeros((260, 346), np.float32))
        with pytest.raises(RecordingError, match="before the previous"):
            w.add_disparity(5, np.zeros((260, 346), np.float32))
        with pytest.raises(RecordingError, match="uint8"):
            w.add_frame("left", 0, np.zeros((260, 346), np.float32))
        with pytest.raises(RecordingError, match="to_yaml"):
            w.set_calibration({"K": 1})
        with pytest.raises(RecordingError, match="written by the writer"):
            w.set_meta({"width": 3})
        with pytest.raises(RecordingError, match="JSON"):
            w.set_meta({"a": object()})


def test_disparity_png_convention(tmp_path):
    d = np.array([[0.0, 1.5, np.nan], [255.99, 12.34567, 1 / 1024]], np.float32)
    write_disparity_png(tmp_path / "d.png", d)
    import cv2

    raw = cv2.imread(str(tmp_path / "d.png"), cv2.IMREAD_UNCHANGED)
    assert raw.dtype == np.uint16
    np.testing.assert_array_equal(raw, [[0, 384, 0], [65533, 3160, 0]])  # 12.34567·256 = 3160.49
    back = read_disparity_png(tmp_path / "d.png")
    np.testing.assert_array_equal(np.isnan(back), [[True, False, True], [False, False, True]])
    assert back[1, 1] == np.float32(3160 / 256)
    with pytest.raises(RecordingError, match="inf"):
        write_disparity_png(tmp_path / "e.png", np.full((2, 2), np.inf, np.float32))


def test_damaged_sequence(tmp_path, stereo):
    left, right = stereo
    seq_dir = tmp_path / "seq"
    write_sequence(seq_dir, left, right, frames=False)
    (seq_dir / "disparity" / "event" / "000001.png").unlink()
    with pytest.raises(RecordingError, match="000001.png"):
        open_sequence(seq_dir)
    (seq_dir / "disparity" / "timestamps.txt").write_text("1\nabc\n")
    with pytest.raises(RecordingError, match="line 2"):
        open_sequence(seq_dir)
    (seq_dir / "disparity" / "timestamps.txt").write_text("")
    (seq_dir / "meta.json").write_text("{not json")
    with pytest.raises(RecordingError, match="meta.json"):
        open_sequence(seq_dir)
    (seq_dir / "meta.json").write_text(json.dumps({"width": 100, "height": 100}))
    with pytest.raises(RecordingError, match="outside the 100x100 sensor"):
        open_sequence(seq_dir).events("left")
    with pytest.raises(RecordingError, match="not a sequence"):
        open_sequence(tmp_path / "nothing")
