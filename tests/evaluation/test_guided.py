"""The guided learned methods: census_pattern answers as hints to the network."""

import csv

import numpy as np
import pytest
import torch

from hybridstereo.cli import main
from hybridstereo.evaluation import METHOD_NAMES
from hybridstereo.evaluation._methods import make_method
from hybridstereo.io.dataset import SequenceWriter, open_sequence
from hybridstereo.learned import (ActiveEventNet, ActiveEventNetPlus, MissingWeightsError, predict, save_weights,
                                  shipped_weights_path)
from hybridstereo.synthetic import blinking_dot_pair, slanted_plane_disparity


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    root = tmp_path_factory.mktemp("data")
    disp = slanted_plane_disparity(64, 128, d0=6.0, dx=0.03, dy=0.0)
    left, right, _ = blinking_dot_pair(disp, duration_us=150_000, dot_density=0.3, rng=5)
    with SequenceWriter(root / "test" / "plane", width=128, height=64) as w:
        w.append_events("left", left)
        w.append_events("right", right)
        for t in (100_000, 150_000):
            w.add_disparity(t, disp)
        w.set_meta({"projector_frequency_hz": 60.0})
    return root


@pytest.fixture(scope="module")
def weights(tmp_path_factory):
    torch.manual_seed(0)
    folder = tmp_path_factory.mktemp("weights")
    return {"activeeventnet": save_weights(ActiveEventNet(max_disp=48), folder / "aen.safetensors"),
            "activeeventnet_plus": save_weights(ActiveEventNetPlus(max_disp=48, num_bins=2), folder / "plus.safetensors")}


def test_guided_methods_are_listed():
    assert {"activeeventnet_guided", "activeeventnet_plus_guided"} <= set(METHOD_NAMES)


@pytest.mark.parametrize("model", ["activeeventnet", "activeeventnet_plus"])
def test_guided_method_runs_census_pattern_first_and_passes_its_answers(dataset, weights, model):
    from hybridstereo.classical import pattern_sgm
    from hybridstereo.learned import load_weights

    seq = open_sequence(dataset / "test" / "plane")
    method = make_method(f"{model}_guided", weights=weights[model], max_disp=32)
    assert method.name == f"{model}_guided" and method.history_us == 500_000
    t = int(seq.label_times_us[1])
    pred = method.predict(seq, t, 50_000)
    assert pred.shape == (64, 128) and pred.dtype == np.float32 and np.isfinite(pred).all()
    # the same as predict() with census_pattern's answers and confidence as hints
    left, right = seq.events("left", 0, t), seq.events("right", 0, t)
    hints, conf = pattern_sgm(left, right, t, 50_000, f_mod=60.0, max_disp=32, return_confidence=True)
    assert np.isfinite(hints).mean() > 0.2
    net = load_weights(weights[model]).eval()
    expected = predict(left, right, model=net, times_us=t, window_us=50_000, hints=hints, hint_confidence=conf)
    np.testing.assert_allclose(pred, expected, atol=1e-5)
    unguided = make_method(model, weights=weights[model]).predict(seq, t, 50_000)
    assert not np.allclose(pred, unguided)


def test_guided_method_without_weights_gives_the_learned_methods_message(tmp_path, monkeypatch):
    with pytest.raises(MissingWeightsError, match="does not exist"):
        make_method("activeeventnet_guided", weights=tmp_path / "none.safetensors")
    from hybridstereo.learned import _weights

    monkeypatch.setattr(_weights, "WEIGHTS_DIR", tmp_path)
    for name in ("activeeventnet", "activeeventnet_guided"):  # same message, naming how to train them
        with pytest.raises(MissingWeightsError, match=r"no shipped weights for 'activeeventnet'.*hybridstereo train"):
            make_method(name)


def test_eval_cli_with_a_guided_method(dataset, weights, tmp_path):
    out = tmp_path / "eval"
    assert main(["eval", "--data", str(dataset), "--methods", "census_pattern,activeeventnet_guided",
                 "--weights", f"activeeventnet_guided={weights['activeeventnet']}", "--max-disp", "32",
                 "--out", str(out)]) == 0
    with open(out / "results.csv") as fh:
        rows = {r["method"]: r for r in csv.DictReader(fh)}
    assert set(rows) == {"census_pattern", "activeeventnet_guided", "floor"}
    assert float(rows["activeeventnet_guided"]["density"]) == 1.0  # dense, unlike its hints
    assert float(rows["census_pattern"]["epe"]) < 1.0


@pytest.mark.skipif(not shipped_weights_path("activeeventnet").is_file(),
                    reason="no shipped weights: hybridstereo/weights/activeeventnet.safetensors does not exist yet")
def test_shipped_weights_guided_is_not_worse_than_unguided(dataset):
    seq = open_sequence(dataset / "test" / "plane")
    t = int(seq.label_times_us[1])
    gt = seq.disparity(1)
    errors = {}
    for name in ("activeeventnet", "activeeventnet_guided"):
        pred = make_method(name, max_disp=32).predict(seq, t, 50_000)
        errors[name] = float(np.nanmean(np.abs(pred - gt)))
    assert errors["activeeventnet_guided"] <= errors["activeeventnet"] + 0.25, errors
