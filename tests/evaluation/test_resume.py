"""Issue 14 resume: eval reuses a stored result only under the same settings, weights, precision and version."""

import json

import numpy as np
import pytest
import torch

from hybridstereo.evaluation import EvalSettings, find_sequences, make_method, run_evaluation
from hybridstereo.io.dataset import SequenceWriter
from hybridstereo.synthetic import blinking_dot_pair, slanted_plane_disparity


class Counting:
    name, num_bins, parameters, device = "counting", 1, None, "cpu"

    def __init__(self, key):
        self.key, self.calls = key, 0

    def predict(self, recording, t_us, window_us):
        self.calls += 1
        return recording.disparity(int(np.searchsorted(recording.label_times_us, t_us)))


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    root = tmp_path_factory.mktemp("data")
    disp = slanted_plane_disparity(40, 60, d0=5.0, dx=0.05, dy=0.0)
    left, right, _ = blinking_dot_pair(disp, duration_us=200_000, rng=0)
    with SequenceWriter(root / "test" / "seq", width=60, height=40) as w:
        w.append_events("left", left)
        w.append_events("right", right)
        for t in (50_000, 100_000, 150_000, 200_000):
            w.add_disparity(t, disp)
    return find_sequences(root, split="test")


@pytest.mark.parametrize("change", [dict(max_labels=2), dict(window_us=40_000), dict(max_disp=96.0)])
def test_other_settings_recompute(dataset, tmp_path, change):
    method = Counting({"max_disp": 32})
    run_evaluation(dataset, [method], tmp_path, EvalSettings(warmup=0))
    first = method.calls
    run_evaluation(dataset, [method], tmp_path, EvalSettings(warmup=0))
    assert method.calls == first  # same key: read back
    rows = run_evaluation(dataset, [method], tmp_path, EvalSettings(warmup=0, **change))
    assert method.calls > first
    stored = json.loads(next((tmp_path / "partial").iterdir()).read_text())
    assert stored["key"] == rows[0]["key"] and all(stored["key"][k] == v for k, v in change.items())


def test_other_method_key_or_library_version_recompute(dataset, tmp_path, monkeypatch):
    run_evaluation(dataset, [Counting({"max_disp": 32})], tmp_path, EvalSettings(warmup=0))
    other = Counting({"max_disp": 64})
    run_evaluation(dataset, [other], tmp_path, EvalSettings(warmup=0))
    assert other.calls > 0
    import hybridstereo

    monkeypatch.setattr(hybridstereo, "__version__", "999.0")
    again = Counting({"max_disp": 64})
    rows = run_evaluation(dataset, [again], tmp_path, EvalSettings(warmup=0))
    assert again.calls > 0 and rows[0]["key"]["version"] == "999.0"


def test_learned_method_key_names_the_weights_and_precision(tmp_path):
    from hybridstereo.learned import ActiveEventNet, save_weights

    torch.manual_seed(0)
    a = save_weights(ActiveEventNet(max_disp=48), tmp_path / "a.safetensors")
    b = save_weights(ActiveEventNet(max_disp=48), tmp_path / "b.safetensors")
    ka = make_method("activeeventnet", weights=a, precision="fp32").key
    kb = make_method("activeeventnet", weights=b, precision="fp32").key
    assert ka["precision"] == "fp32" and len(ka["weights_sha256"]) == 64
    assert ka["weights_sha256"] != kb["weights_sha256"]
    assert make_method("census", max_disp=32).key != make_method("census", max_disp=64).key
