"""predict(runtime=): ONNX Runtime gives torch's answers, ``auto`` measures once and reuses its record."""

import json

import numpy as np
import pytest
import torch

from hybridstereo.learned import (ActiveEventNet, ActiveEventNetPlusSeeded, GuidanceSettings, ModelSettingsError,
                                  export_onnx, predict)

from .conftest import randomise_batchnorm, small_pair

ort = pytest.importorskip("onnxruntime")


@pytest.fixture(autouse=True)
def _cache(tmp_path, monkeypatch):
    """Each test its own cache folder, and predict's default left to the test."""
    monkeypatch.setenv("HYBRIDSTEREO_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.delenv("HYBRIDSTEREO_RUNTIME", raising=False)
    monkeypatch.delenv("OMP_WAIT_POLICY", raising=False)
    return tmp_path / "cache"


def _seeded_net(seed=0):
    torch.manual_seed(seed)
    net = randomise_batchnorm(ActiveEventNetPlusSeeded(max_disp=48, num_bins=2)).eval()
    for layer in (net.refine.context, net.refine.residual):  # zero at initialisation: make them matter
        torch.nn.init.normal_(layer.weight, std=0.05)
    return net


def _seed(batch=2, height=64, width=128):
    g = torch.Generator().manual_seed(3)
    seed = torch.full((batch, height, width), float("nan"))
    rows = torch.rand(batch, height, width, generator=g) < 0.4
    seed[rows] = 10 + 20 * torch.rand(int(rows.sum()), generator=g)
    seed[1] = float("nan")  # the second map has no seed at all: the coarse answer starts it
    return seed, torch.where(torch.isfinite(seed), torch.rand(batch, height, width, generator=g), float("nan"))


def test_onnxruntime_gives_torchs_answers_for_the_seeded_network():
    net = _seeded_net()
    left, right = small_pair(batch=2, bins=2, seed=1)
    seed, confidence = _seed()
    ref = predict(left, right, model=net, hints=seed, hint_confidence=confidence, return_confidence=True,
                  runtime="torch")
    out = predict(left, right, model=net, hints=seed, hint_confidence=confidence, return_confidence=True,
                  runtime="onnxruntime")
    for a, b in zip(ref, out):
        assert a.shape == b.shape == (2, 64, 128)
        assert (a - b).abs().max() < 1e-3
    assert (ref[0] - seed.nan_to_num(0)).abs().mean() > 0.1  # the residual does change the seed


def test_seeded_export_names_its_inputs_and_outputs(tmp_path):
    import onnx

    path = export_onnx(_seeded_net(), tmp_path / "seeded.onnx", height=64, width=128)
    graph = onnx.load(str(path)).graph
    assert [i.name for i in graph.input] == ["left", "right", "seed", "seed_confidence", "filled", "distance"]
    assert [o.name for o in graph.output] == ["disparity", "confidence"]
    parts = {part: onnx.load(str(export_onnx(_seeded_net(), tmp_path / f"{part}.onnx", height=64, width=128,
                                             part=part))).graph for part in ("features", "decode")}
    assert [i.name for i in parts["features"].input] == ["left", "right"]
    assert [o.name for o in parts["features"].output] == ["features_left", "features_right"]
    assert [i.name for i in parts["decode"].input] == ["features_left", "features_right", "reference", "seed",
                                                       "seed_confidence", "filled", "distance"]
    assert [o.name for o in parts["decode"].output] == ["disparity", "confidence"]
    with pytest.raises(ModelSettingsError, match="only the seeded network"):
        export_onnx(ActiveEventNet(max_disp=48), tmp_path / "aen.onnx", height=64, width=128, part="features")
    with pytest.raises(ModelSettingsError, match="part must be"):
        export_onnx(_seeded_net(), tmp_path / "x.onnx", height=64, width=128, part="heads")


def test_onnxruntime_gives_activeeventnets_confidence():
    torch.manual_seed(0)
    net = randomise_batchnorm(ActiveEventNet(max_disp=48)).eval()
    left, right = small_pair(batch=2, seed=2)
    ref = predict(left, right, model=net, return_confidence=True, runtime="torch")
    out = predict(left, right, model=net, return_confidence=True, runtime="onnxruntime")
    for a, b in zip(ref, out):
        assert (a - b).abs().max() < 1e-3


def test_auto_measures_once_records_the_choice_and_follows_it(_cache):
    torch.manual_seed(7)  # weights no other test exports (this process keeps its sessions)
    net = randomise_batchnorm(ActiveEventNet(max_disp=48)).eval()
    left, right = small_pair(seed=4)
    auto = predict(left, right, model=net)  # the default is auto
    choices = json.loads((_cache / "runtime_choices.json").read_text())
    (key, record), = choices.items()
    assert record["runtime"] in ("torch", "onnxruntime") and record["torch_ms"] > 0 and record["onnxruntime_ms"] > 0
    assert "ActiveEventNet-" in key and "64x128" in key and "threads" in key
    assert len(list((_cache / "onnx").glob("*.onnx"))) == 1
    assert torch.equal(auto, predict(left, right, model=net, runtime=record["runtime"]))
    # a later call follows the record, whichever it says, without timing again
    for runtime in ("torch", "onnxruntime"):
        (_cache / "runtime_choices.json").write_text(json.dumps({key: dict(record, runtime=runtime)}))
        assert torch.equal(predict(left, right, model=net), predict(left, right, model=net, runtime=runtime))
        assert json.loads((_cache / "runtime_choices.json").read_text())[key]["runtime"] == runtime


def test_auto_keeps_torch_where_onnxruntime_cannot_run(_cache):
    torch.manual_seed(0)
    net = randomise_batchnorm(ActiveEventNet(max_disp=48)).eval()
    left, right = small_pair(seed=5)
    hints = torch.full((1, 64, 128), 12.0)
    guided = predict(left, right, model=net, hints=hints)
    assert torch.equal(guided, predict(left, right, model=net, hints=hints, runtime="torch"))
    assert not (_cache / "runtime_choices.json").exists() and not (_cache / "onnx").exists()


def test_auto_keeps_torch_beside_spinning_openmp_threads(_cache, monkeypatch):
    torch.manual_seed(1)
    net = randomise_batchnorm(ActiveEventNet(max_disp=48)).eval()
    left, right = small_pair(seed=6)
    monkeypatch.setenv("OMP_WAIT_POLICY", "active")
    threads = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        in_torch = predict(left, right, model=net, runtime="torch")
        assert torch.equal(predict(left, right, model=net), in_torch)
        assert not (_cache / "runtime_choices.json").exists() and not (_cache / "onnx").exists()
        explicit = predict(left, right, model=net, runtime="onnxruntime")  # asked for: still honoured
        assert (explicit - in_torch).abs().max() < 1e-3 and (_cache / "onnx").exists()
    finally:
        torch.set_num_threads(threads)


def test_explicit_onnxruntime_says_why_it_cannot_run(monkeypatch):
    net = ActiveEventNet(max_disp=48).eval()
    left, right = small_pair()
    with pytest.raises(ModelSettingsError, match="hints, guidance and frames"):
        predict(left, right, model=net, hints=torch.full((1, 64, 128), 12.0),
                guidance=GuidanceSettings(), runtime="onnxruntime")
    with pytest.raises(ModelSettingsError, match="runtime must be one of"):
        predict(left, right, model=net, runtime="tensorrt")
    monkeypatch.setenv("HYBRIDSTEREO_RUNTIME", "fast")
    with pytest.raises(ModelSettingsError, match="HYBRIDSTEREO_RUNTIME"):
        predict(left, right, model=net)
    monkeypatch.setenv("HYBRIDSTEREO_RUNTIME", "torch")
    predict(left, right, model=net)


def test_a_read_only_cache_still_runs(_cache, tmp_path, monkeypatch):
    blocker = tmp_path / "file"
    blocker.write_text("")
    monkeypatch.setenv("HYBRIDSTEREO_CACHE_DIR", str(blocker / "cache"))  # under a file: cannot be created
    torch.manual_seed(0)
    net = randomise_batchnorm(ActiveEventNet(max_disp=48)).eval()
    left, right = small_pair(seed=6)
    out = predict(left, right, model=net, runtime="onnxruntime")
    assert (out - predict(left, right, model=net, runtime="torch")).abs().max() < 1e-3
    assert np.isfinite(predict(left, right, model=net).numpy()).all()


def test_auto_times_the_seeded_network_on_one_new_bin_and_follows_the_record(_cache):
    net = _seeded_net(seed=3)
    left, right = small_pair(batch=1, bins=2, seed=7)
    seed, confidence = (x[:1] for x in _seed())
    auto = predict(left, right, model=net, hints=seed, hint_confidence=confidence)
    (key, record), = json.loads((_cache / "runtime_choices.json").read_text()).items()
    assert "ActiveEventNetPlusSeeded-" in key and key.endswith("| one new bin")
    assert record["runtime"] in ("torch", "onnxruntime") and record["torch_ms"] > 0 and record["onnxruntime_ms"] > 0
    assert torch.equal(auto, predict(left, right, model=net, hints=seed, hint_confidence=confidence,
                                     runtime=record["runtime"]))


def test_onnxruntime_follows_weights_changed_in_place():
    torch.manual_seed(4)
    net = randomise_batchnorm(ActiveEventNet(max_disp=48)).eval()
    left, right = small_pair(seed=8)
    before = predict(left, right, model=net, runtime="onnxruntime")
    with torch.no_grad():  # as a training step between two calls does
        for p in net.parameters():
            p.add_(0.2 * p.abs().mean() * torch.randn_like(p))
    after = predict(left, right, model=net, runtime="onnxruntime")
    assert (after - predict(left, right, model=net, runtime="torch")).abs().max() < 1e-3
    assert (after - before).abs().max() > 1e-2
