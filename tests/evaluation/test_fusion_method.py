"""The events + frames method of ``hybridstereo eval``: frames from the recording at a frame rate, modality option."""

import csv

import numpy as np
import pytest
import torch

from hybridstereo.cli import main
from hybridstereo.evaluation import METHOD_NAMES
from hybridstereo.evaluation._methods import make_method
from hybridstereo.io.dataset import SequenceWriter, open_sequence
from hybridstereo.learned import ActiveEventNetPlusFusion, ModelSettingsError, load_weights, predict, save_weights
from hybridstereo.learned import MissingFramesError
from hybridstereo.synthetic import blinking_dot_pair, slanted_plane_disparity

FRAME_TIMES_US = (40_000, 80_000, 120_000)  # 25 Hz
H, W = 64, 128


def _write(folder, frames: bool):
    disp = slanted_plane_disparity(H, W, d0=6.0, dx=0.03, dy=0.0)
    left, right, _ = blinking_dot_pair(disp, duration_us=150_000, dot_density=0.3, rng=5)
    rng = np.random.default_rng(0)
    with SequenceWriter(folder, width=W, height=H) as w:
        w.append_events("left", left)
        w.append_events("right", right)
        for t in (50_000, 100_000, 150_000):
            w.add_disparity(t, disp)
        if frames:
            for t in FRAME_TIMES_US:
                w.add_frame("left", t, rng.integers(0, 256, (H, W), dtype=np.uint8))
                w.add_frame("right", t, rng.integers(0, 256, (H, W), dtype=np.uint8))
        w.set_meta({"projector_frequency_hz": 60.0, "light": "normal", "motion": "static"})


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    root = tmp_path_factory.mktemp("data")
    _write(root / "test" / "framed", frames=True)
    _write(root / "plain" / "test" / "plain", frames=False)
    return root


@pytest.fixture(scope="module")
def weights(tmp_path_factory):
    folder = tmp_path_factory.mktemp("weights")
    out = {}
    for modality in ("events+frames", "frames"):
        torch.manual_seed(0)
        out[modality] = save_weights(ActiveEventNetPlusFusion(max_disp=48, num_bins=2, modality=modality),
                                     folder / f"{modality.replace('+', '_')}.safetensors")
    return out


def test_fusion_method_takes_the_newest_frame_at_the_frame_rate(dataset, weights):
    assert "activeeventnet_plus_fusion" in METHOD_NAMES
    seq = open_sequence(dataset / "test" / "framed")
    method = make_method("activeeventnet_plus_fusion", weights=weights["events+frames"], frame_rate_hz=12.5)
    assert method.num_bins == 2 and method.frame_rate_hz == 12.5
    net = load_weights(weights["events+frames"]).eval()
    t = 100_000
    left, right = seq.events("left", 0, t), seq.events("right", 0, t)
    fl, fr = (np.stack([img for _, img in seq.frames(c)]) for c in ("left", "right"))
    # 12.5 Hz keeps the last frame of each 80 ms period (80 and 120 ms): at 100 ms the 80 ms frame
    expected = predict(left, right, model=net, times_us=t, window_us=50_000, frames_left=fl[1:], frames_right=fr[1:],
                       frame_times_us=FRAME_TIMES_US[1:])
    np.testing.assert_allclose(method.predict(seq, t, 50_000), expected, atol=1e-4)  # BatchNorm folded
    # at 25 Hz every frame is kept: the same 80 ms frame is the newest at 100 ms, but not at 50 ms
    at_25 = make_method("activeeventnet_plus_fusion", weights=weights["events+frames"], frame_rate_hz=25)
    np.testing.assert_allclose(at_25.predict(seq, t, 50_000), expected, atol=1e-4)
    events_only = make_method("activeeventnet_plus_fusion", weights=weights["events+frames"], modality="events")
    np.testing.assert_allclose(events_only.predict(seq, t, 50_000),
                               predict(left, right, model=net, times_us=t, window_us=50_000), atol=1e-4)
    assert not np.allclose(events_only.predict(seq, t, 50_000), expected, atol=1e-2)


def test_frames_only_method_answers_nothing_before_the_first_frame(dataset, weights):
    seq = open_sequence(dataset / "test" / "framed")
    method = make_method("activeeventnet_plus_fusion", weights=weights["frames"], frame_rate_hz=25)
    early = method.predict(seq, 30_000, 10_000)
    assert early.shape == (H, W) and np.isnan(early).all()
    later = method.predict(seq, 100_000, 50_000)
    assert np.isfinite(later).all()


def test_fusion_method_errors(dataset, weights):
    plain = open_sequence(dataset / "plain" / "test" / "plain")
    method = make_method("activeeventnet_plus_fusion", weights=weights["events+frames"], frame_rate_hz=15)
    with pytest.raises(MissingFramesError, match="--aps-rate"):
        method.predict(plain, 100_000, 50_000)
    with pytest.raises(ModelSettingsError, match="trained for 'frames'"):
        make_method("activeeventnet_plus_fusion", weights=weights["frames"], modality="events+frames")
    too_fast = make_method("activeeventnet_plus_fusion", weights=weights["events+frames"], frame_rate_hz=100)
    with pytest.raises(ValueError, match="above the recording"):
        too_fast.predict(open_sequence(dataset / "test" / "framed"), 100_000, 50_000)


def test_eval_cli_with_the_fusion_method(dataset, weights, tmp_path):
    out = tmp_path / "eval"
    assert main(["eval", "--data", str(dataset), "--methods", "activeeventnet_plus_fusion",
                 "--weights", f"activeeventnet_plus_fusion={weights['events+frames']}", "--frame-rate", "25",
                 "--modality", "events+frames", "--out", str(out)]) == 0
    with open(out / "results.csv") as fh:
        row, floor = list(csv.DictReader(fh))
    assert row["method"] == "activeeventnet_plus_fusion" and float(row["density"]) == 1.0
    assert floor["method"] == "floor" and floor["n_frames"] == row["n_frames"]
    assert int(row["n_frames"]) == 2  # labels at 100 and 150 ms have 2 bins of 50 ms before them
