"""`hybridstereo run` on an AEDAT4 as dv-processing writes it: files, run.json, and eval's maps."""

import json

import cv2
import numpy as np
import pytest

from hybridstereo.cli import main
from hybridstereo.evaluation import EvalSettings, find_sequences, make_method, run_evaluation
from hybridstereo.io.dataset import read_disparity_png
from hybridstereo.pipeline import DepthPipeline, RunError, RunSettings

from .conftest import F_MOD_HZ, LABELS_US, LEFT, RIGHT


def _times(path):
    return [int(line) for line in path.read_text().splitlines() if line and not line.startswith("#")]


def _eval_predictions(seq_dir, method, tmp_path, window_us=50_000):
    preds = {}

    def keep(sequence, m, index, recording, pred):
        preds[int(recording.label_times_us[index])] = pred

    run_evaluation(find_sequences(seq_dir), [make_method(method, max_disp=96)], tmp_path / "eval",
                   EvalSettings(window_us=window_us, warmup=0), on_prediction=keep)
    return preds


def test_run_writes_every_output_and_equals_eval(dv_recording, tmp_path):
    root, _, _, _ = dv_recording
    times = tmp_path / "times.txt"
    times.write_text("# label times\n" + "\n".join(str(t) for t in LABELS_US) + "\n")
    out = tmp_path / "run"
    assert main(["run", str(root / "stereo.aedat4"), "--out", str(out), "--calibration", str(root / "calibration.json"),
                 "--method", "census_pattern", "--times", str(times), "--window-us", "50000",
                 "--f-mod", str(F_MOD_HZ)]) == 0
    info = json.loads((out / "run.json").read_text())
    assert info["input"]["left"] == LEFT and info["input"]["right"] == RIGHT  # found from the calibration
    assert info["t_offset_us"] == 1_700_000_000_000_000
    assert info["method"]["name"] == "census_pattern" and info["method"]["window_us"] == 50_000
    assert info["method"]["used_history_us"] == 550_000 and info["method"]["needed_history_us"] == 50_000
    assert np.array(info["calibration"]["P2"]).shape == (3, 4) and np.array(info["calibration"]["Q"]).shape == (4, 4)
    assert info["versions"]["hybridstereo"] and info["cpu"]["model"] is not None
    assert info["short_history_outputs"] == [0, 1, 2, 3, 4]  # 0.3 s of events < the 0.55 s it uses
    assert _times(out / "timestamps.txt") == list(LABELS_US)
    assert info["summary"]["outputs"] == 5 and info["summary"]["outputs_per_s"] > 0
    assert all(r["latency_ms"] > 0 for r in info["outputs"])
    video = out / info["video"]
    cap = cv2.VideoCapture(str(video))
    assert cap.isOpened() and int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == 5
    figure = cv2.imread(str(out / "figures" / "000000.png"))
    assert figure.shape[1] > 3 * 346  # events | disparity + bar | depth + bar

    preds = _eval_predictions(root / "seq", "census_pattern", tmp_path)
    assert sorted(preds) == list(LABELS_US)
    for k, t in enumerate(LABELS_US):
        disp = read_disparity_png(out / "disparity" / f"{k:06d}.png")
        expected = np.where(np.isfinite(preds[t]), np.round(preds[t].astype(np.float64) * 256) / 256, np.nan)
        np.testing.assert_array_equal(disp, expected.astype(np.float32))
        depth = np.load(out / "depth" / f"{k:06d}.npy")
        with np.errstate(divide="ignore", invalid="ignore"):
            np.testing.assert_allclose(depth, 340.0 * 0.06 / preds[t], rtol=1e-6)
        depth_mm = cv2.imread(str(out / "depth" / f"{k:06d}.png"), cv2.IMREAD_UNCHANGED)
        assert depth_mm.dtype == np.uint16 and ((depth_mm > 0) == np.isfinite(depth)).all()
        assert np.load(out / "confidence" / f"{k:06d}.npy").shape == (260, 346)
        assert np.isfinite(preds[t]).mean() > 0.01  # the maps answer: no silent empty maps


@pytest.mark.parametrize("method", ["sgbm", "census"])
def test_library_maps_equal_eval_bit_for_bit(dv_recording, tmp_path, method):
    root, _, _, _ = dv_recording
    preds = _eval_predictions(root / "seq", method, tmp_path)
    with DepthPipeline(root / "stereo.aedat4", calibration=root / "calibration.json", method=method,
                       times_us=LABELS_US, window_us=50_000) as pipeline:
        frames = list(pipeline)
    assert [f.t_us for f in frames] == list(LABELS_US)
    for f in frames:
        np.testing.assert_array_equal(f.disparity, preds[f.t_us])
        assert f.confidence is not None and f.depth_m is not None


def test_rate_outputs_start_when_the_needed_history_is_there(dv_recording, tmp_path):
    root, left, right, _ = dv_recording
    result = __import__("hybridstereo").run(root / "stereo.aedat4", tmp_path / "r", method="census_pattern",
                                            rate_hz=20, left_camera="00000499", right_camera="00000500",
                                            outputs=("disparity",), echo=None)
    first_event = min(left.t_start_us, right.t_start_us)
    times = _times(tmp_path / "r" / "timestamps.txt")
    assert times[0] == first_event + 150_000  # f_mod unknown: events over 0.1 s to estimate it
    assert np.all(np.diff(times) == 50_000) and times[-1] <= max(left.t_end_us, right.t_end_us) + 1
    assert result["outputs"] == len(times) and result["window_us"] == 50_000
    info = json.loads((tmp_path / "r" / "run.json").read_text())
    assert info["calibration"] is None and not (tmp_path / "r" / "depth").exists()
    for k in range(len(times)):
        assert np.isfinite(read_disparity_png(tmp_path / "r" / "disparity" / f"{k:06d}.png")).any()


def test_auto_picks_a_method_that_keeps_up_and_says_why(dv_recording, tmp_path):
    root, _, _, _ = dv_recording
    with DepthPipeline(root / "stereo.aedat4", calibration=root / "calibration.json", rate_hz=0.5,
                       end_us=200_000) as pipeline:
        assert pipeline.method.name == "census_pattern"  # 2 s per output is enough for the first choice
        assert pipeline.auto_trials[0]["method"] == "census_pattern" and pipeline.auto_trials[0]["ms"] > 0


def test_unknown_cameras_and_bad_settings_are_named(dv_recording, tmp_path, capsys):
    root, _, _, _ = dv_recording
    with pytest.raises(RunError, match=r"cannot tell which camera is left: the input has \['DAVIS346_00000499'"):
        DepthPipeline(root / "stereo.aedat4", method="sgbm")
    with pytest.raises(RunError, match="matches none"):
        DepthPipeline(root / "stereo.aedat4", method="sgbm", left="0000777", right=RIGHT)
    with pytest.raises(RunError, match="unknown method 'psm'"):
        DepthPipeline(root / "stereo.aedat4", method="psm", left=LEFT, right=RIGHT)
    with pytest.raises(RunError, match="give rate_hz or times_us"):
        RunSettings(rate_hz=10, times_us=(1, 2))
    with pytest.raises(RunError, match=r"times_us\[1\] = 5 µs follows 9 µs"):
        RunSettings(times_us=(9, 5))
    from hybridstereo.geometry import StereoCalibration

    with pytest.raises(RunError, match="calibration is for 320x240 px but cameras"):
        DepthPipeline(root / "stereo.aedat4", method="sgbm", left=LEFT, right=RIGHT,
                      calibration=StereoCalibration.ideal(320, 240))
    bad = tmp_path / "times.txt"
    bad.write_text("100000\nsoon\n")
    code = main(["run", str(root / "stereo.aedat4"), "--out", str(tmp_path / "x"), "--times", str(bad)])
    assert code == 2 and "line 2: expected an integer time in µs, got 'soon'" in capsys.readouterr().err
    code = main(["run", str(root / "stereo.aedat4"), "--out", str(tmp_path / "y"), "--method", "sgbm"])
    assert code == 2 and "pass --left NAME --right NAME" in capsys.readouterr().err


def test_network_maps_equal_eval_within_1e4_px(dv_recording, tmp_path):
    from hybridstereo.learned import shipped_weights_path

    assert shipped_weights_path("activeeventnet").is_file(), "the repository ships ActiveEventNet weights"
    root, _, _, _ = dv_recording
    times = LABELS_US[1:3]
    preds = _eval_predictions(root / "seq", "activeeventnet", tmp_path)
    with DepthPipeline(root / "stereo.aedat4", calibration=root / "calibration.json", method="activeeventnet",
                       times_us=times, window_us=50_000) as pipeline:
        frames = list(pipeline)
    assert [f.t_us for f in frames] == list(times)
    for f in frames:
        assert np.isfinite(f.disparity).all()  # a network answers every pixel
        np.testing.assert_allclose(f.disparity, preds[f.t_us], rtol=0, atol=1e-4)
