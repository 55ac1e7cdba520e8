"""convert / ``hybridstereo convert``: format chains preserve every event and the absolute time."""

import numpy as np
import pytest

from hybridstereo.cli import main
from hybridstereo.io import RecordingError, convert, open
from hybridstereo.io.aedat4 import TRIGGER_DTYPE, write_aedat4
from hybridstereo.io.h5 import write_h5
from hybridstereo.io.text import write_text

T0 = 1_700_000_000_000_000


def test_aedat4_to_sequence_to_aedat4(tmp_path, stereo):
    left, right = stereo
    trig = np.array([(10, 1), (20, 2)], dtype=TRIGGER_DTYPE)
    src = tmp_path / "in.aedat4"
    write_aedat4(src, {"DAVIS346_LEFT": left, "DAVIS346_RIGHT": right}, triggers={"DAVIS346_LEFT": trig},
                 t_offset_us=T0)
    seen = []
    info = convert(src, tmp_path / "seq", window_us=30_000, progress=lambda d, n: seen.append((d, n)))
    assert info["format"] == "sequence" and info["events"] == {"DAVIS346_LEFT": len(left),
                                                               "DAVIS346_RIGHT": len(right)}
    assert seen[-1][0] == seen[-1][1] and len(seen) == seen[-1][1] > 2
    with open(tmp_path / "seq") as seq:
        assert seq.t_offset_us == T0 and seq.cameras == ("left", "right")
        assert seq.events("left").equals(left) and seq.events("right").equals(right)
        assert seq.meta["source_format"] == "aedat4"
    convert(tmp_path / "seq", tmp_path / "back.aedat4")
    with open(tmp_path / "back.aedat4") as rec:
        assert rec.cameras == ("left", "right") and rec.t_offset_us == T0
        assert rec.events("left").equals(left)
    convert(src, tmp_path / "again.aedat4")
    with open(tmp_path / "again.aedat4") as rec:
        np.testing.assert_array_equal(rec.triggers("left"), trig)


@pytest.mark.parametrize("out", ["x.h5", "x.npz", "x.bag", "x.txt"])
def test_one_camera_chains(tmp_path, stream, out):
    src = tmp_path / "in.h5"
    write_h5(src, stream)
    convert(src, tmp_path / out)
    with open(tmp_path / out, sensor_size=(346, 260) if out.endswith(".txt") else None) as rec:
        back = rec.events(rec.cameras[0])
        np.testing.assert_array_equal(back.t + rec.t_offset_us, stream.t)
        np.testing.assert_array_equal(back.x, stream.x)
        np.testing.assert_array_equal(back.y, stream.y)
        np.testing.assert_array_equal(back.p, stream.p)


def test_errors(tmp_path, stereo):
    left, right = stereo
    src = tmp_path / "in.aedat4"
    write_aedat4(src, {"A": left, "B": right})
    with pytest.raises(RecordingError, match="one camera"):
        convert(src, tmp_path / "x.h5")
    with pytest.raises(RecordingError, match="neither left nor right"):
        convert(src, tmp_path / "seq")
    with pytest.raises(RecordingError, match="output format"):
        convert(src, tmp_path / "x.mp4")
    convert(src, tmp_path / "b.h5", cameras=["B"])
    with open(tmp_path / "b.h5") as rec:
        assert rec.events(rec.cameras[0]).equals(right)


def test_cli(tmp_path, stream, capsys):
    src = tmp_path / "in.txt"
    write_text(src, stream, t_unit="s")
    assert main(["convert", str(src), str(tmp_path / "out.h5"), "--quiet"]) == 0
    out = capsys.readouterr().out
    assert "input t unit s" in out and f"events: {len(stream)}" in out
    with open(tmp_path / "out.h5") as rec:
        assert rec.events(rec.cameras[0]).equals(stream)
    (tmp_path / "junk.h5").write_bytes(b"\x00" * 100)
    assert main(["convert", str(tmp_path / "junk.h5"), str(tmp_path / "o.h5"), "--quiet"]) == 2
    assert "unrecognised" in capsys.readouterr().err
    assert main(["convert", str(src), str(tmp_path / "p.h5"), "--window-ms", "7"]) == 0  # with the tqdm bar


def test_cli_names_the_pair(tmp_path, stereo, capsys):
    left, right = stereo
    src = tmp_path / "serials.aedat4"
    write_aedat4(src, {"DAVIS346_00000499": left, "DAVIS346_00000501": right})
    assert main(["convert", str(src), str(tmp_path / "seq"), "--quiet", "--left", "DAVIS346_00000499",
                 "--right", "DAVIS346_00000501"]) == 0
    with open(tmp_path / "seq") as seq:
        assert seq.events("left").equals(left) and seq.events("right").equals(right)
