"""`hybridstereo eval` end to end on a tiny dataset in our layout."""

import csv

import cv2
import numpy as np
import pytest

from hybridstereo.cli import main
from hybridstereo.evaluation import make_method
from hybridstereo.io.dataset import SequenceWriter
from hybridstereo.synthetic import blinking_dot_pair, slanted_plane_disparity


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    root = tmp_path_factory.mktemp("data")
    disp = slanted_plane_disparity(80, 128, d0=6.0, dx=0.03, dy=0.0)
    left, right, _ = blinking_dot_pair(disp, duration_us=150_000, dot_density=0.3, rng=5)
    with SequenceWriter(root / "test" / "plane", width=128, height=80) as w:
        w.append_events("left", left)
        w.append_events("right", right)
        for t in (50_000, 100_000, 150_000):
            w.add_disparity(t, disp)
        w.set_meta({"projector_frequency_hz": 60.0, "light": "normal"})
    return root


def test_eval_writes_tables_and_figures(dataset, tmp_path):
    out = tmp_path / "eval"
    assert main(["eval", "--data", str(dataset), "--methods", "sgbm,census", "--out", str(out),
                 "--max-disp", "32", "--figures", "1"]) == 0
    with open(out / "results.csv") as fh:
        rows = {r["method"]: r for r in csv.DictReader(fh)}
    assert set(rows) == {"sgbm", "census", "floor"}
    assert float(rows["sgbm"]["epe"]) < float(rows["floor"]["epe"])  # matching beats one constant
    for r in (rows["sgbm"], rows["census"]):
        assert r["sequence"] == "test/plane"
        assert float(r["epe"]) < 1.0 and float(r["density"]) > 0.3 and float(r["ms"]) > 0
    assert "### Overall" in (out / "results.md").read_text()
    figure = out / "figures" / "test__plane__000001.png"
    image = cv2.imread(str(figure))
    # 7 panels (events, ground truth, colour bar, 2 × (disparity, error)) wrap to two rows of at most 6
    assert 6 * 128 < image.shape[1] < 7 * 128 and 2 * 80 < image.shape[0] < 3 * 80 + 100, image.shape


def test_unknown_method_is_a_clear_error():
    with pytest.raises(ValueError, match="unknown method 'psm'; choose from sgbm"):
        make_method("psm")


def test_learned_method_without_weights_says_how_to_get_them(tmp_path):
    from hybridstereo.learned import MissingWeightsError

    with pytest.raises(MissingWeightsError, match="does not exist"):
        make_method("activeeventnet", weights=tmp_path / "none.safetensors")


def test_pattern_method_uses_the_known_projector_frequency(dataset):
    from hybridstereo.io.dataset import open_sequence

    seq = open_sequence(dataset / "test" / "plane")
    method = make_method("census_pattern", max_disp=32)
    pred = method.predict(seq, int(seq.label_times_us[0]), 50_000)  # 50 ms: too short to estimate f_mod
    gt = seq.disparity(0)
    both = np.isfinite(pred) & np.isfinite(gt)
    assert both.mean() > 0.2 and np.abs(pred[both] - gt[both]).mean() < 1.0
