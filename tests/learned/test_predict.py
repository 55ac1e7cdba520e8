"""predict(): shapes, padding, event streams, weights files (safetensors only, typed errors)."""

import json

import numpy as np
import pytest
import torch

from hybridstereo import ShapeError, UnsupportedPrecisionError
from hybridstereo.learned import (ActiveEventNet, ActiveEventNetPlus, MissingWeightsError, ModelSettingsError,
                                  WeightsError, load_weights, pad_for_network, predict, save_weights)
from hybridstereo.learned import _weights
from hybridstereo.synthetic import blinking_dot_pair

from ..conftest import requires_bf16
from .conftest import randomise_batchnorm, small_pair


@pytest.fixture(scope="module")
def tiny_net():
    torch.manual_seed(0)
    return randomise_batchnorm(ActiveEventNet(max_disp=48)).eval()


def test_predict_ready_tensors_shapes_and_dtype(tiny_net):
    left, right = small_pair(batch=2)
    out = predict(left.numpy(), right.numpy(), model=tiny_net)
    assert isinstance(out, np.ndarray) and out.shape == (2, 64, 128) and out.dtype == np.float32
    with torch.no_grad():
        assert np.allclose(out, tiny_net(left, right).numpy(), atol=1e-6)
    single = predict(left[0].numpy(), right[0].numpy(), model=tiny_net)
    assert single.shape == (64, 128) and np.allclose(single, out[0], atol=1e-6)


def test_predict_tensor_in_tensor_out_on_the_input_device(tiny_net, device):
    """kornia's habit: a tensor gives a tensor on its device (the network runs there); NumPy gives NumPy."""
    left, right = (x.to(device) for x in small_pair(batch=2))
    out, conf = predict(left, right, model=tiny_net, return_confidence=True, precision="fp32")
    assert isinstance(out, torch.Tensor) and isinstance(conf, torch.Tensor)
    assert out.device == left.device and conf.device == left.device and out.dtype == torch.float32
    assert out.shape == conf.shape == (2, 64, 128)
    as_numpy = predict(left.cpu().numpy(), right.cpu().numpy(), model=tiny_net, precision="fp32",
                       device=left.device)
    assert isinstance(as_numpy, np.ndarray)
    np.testing.assert_allclose(out.cpu().numpy(), as_numpy, atol=1e-5)
    single = predict(left[0], right[0], model=tiny_net, precision="fp32")
    assert isinstance(single, torch.Tensor) and single.shape == (64, 128)


def test_predict_pads_and_crops_back(tiny_net):
    left, right = small_pair(height=60, width=120)
    out, conf = predict(left, right, model=tiny_net, return_confidence=True)
    assert out.shape == conf.shape == (1, 60, 120)
    padded_l, top = pad_for_network(left, 12)
    padded_r, _ = pad_for_network(right, 12)
    assert top == 4 and padded_l.shape[-2:] == (64, 128)
    with torch.no_grad():
        expected = tiny_net(padded_l, padded_r)[:, top:, :120]
    assert np.allclose(out, expected.numpy(), atol=1e-6)
    assert torch.equal(left, small_pair(height=60, width=120)[0])  # caller's tensor unchanged


def test_predict_auto_precision_is_fp32_without_amx(tiny_net, monkeypatch):
    left, right = small_pair()
    fp32 = predict(left, right, model=tiny_net, precision="fp32")
    monkeypatch.setenv("HYBRIDSTEREO_NO_BF16", "1")  # any CPU now behaves as one without bf16
    assert np.allclose(predict(left, right, model=tiny_net), fp32, atol=1e-5)  # the default is "auto"
    with pytest.raises(UnsupportedPrecisionError, match="HYBRIDSTEREO_NO_BF16.*fp32"):
        predict(left, right, model=tiny_net, precision="bf16")


@requires_bf16
def test_predict_bf16_is_close_to_fp32(tiny_net):
    left, right = small_pair()
    fp32 = predict(left, right, model=tiny_net, precision="fp32")
    bf16 = predict(left, right, model=tiny_net, precision="bf16")
    assert isinstance(bf16, torch.Tensor) and bf16.dtype == torch.float32  # tensors in, float32 tensors out
    assert (bf16 - fp32).abs().mean() < 1.0
    as_numpy = predict(left.numpy(), right.numpy(), model=tiny_net, precision="bf16")
    assert isinstance(as_numpy, np.ndarray) and as_numpy.dtype == np.float32


def test_predict_from_event_streams_matches_paper_image_input(tiny_net):
    from hybridstereo.representations import paper_image

    disparity = np.full((64, 128), 6.0, dtype=np.float32)
    left, right, _ = blinking_dot_pair(disparity, duration_us=60_000, rng=0)
    times = np.array([30_000, 60_000])
    out = predict(left, right, model=tiny_net, times_us=times, window_us=30_000)
    images = [torch.from_numpy(paper_image(s, times_us=times, window_us=30_000)) for s in (left, right)]
    assert out.shape == (2, 64, 128)
    assert np.allclose(out, predict(*images, model=tiny_net), atol=1e-6)
    assert np.allclose(predict(left, right, model=tiny_net, times_us=times), out)  # window = spacing
    assert predict(left, right, model=tiny_net, times_us=30_000, window_us=30_000).shape == (64, 128)
    with pytest.raises(ShapeError, match="times_us"):
        predict(left, right, model=tiny_net)


def test_predict_plus_from_streams_uses_causal_bins():
    from hybridstereo.representations import paper_image

    torch.manual_seed(1)
    net = randomise_batchnorm(ActiveEventNetPlus(max_disp=48, num_bins=2)).eval()
    left, right, _ = blinking_dot_pair(np.full((32, 64), 4.0, np.float32), duration_us=60_000, rng=1)
    out = predict(left, right, model=net, times_us=[40_000], window_us=20_000)
    bins = [torch.from_numpy(paper_image(s, times_us=[20_000, 40_000], window_us=20_000))[None] for s in (left, right)]
    assert out.shape == (1, 32, 64)
    assert np.allclose(out, predict(*bins, model=net), atol=1e-6)


def test_bad_arguments(tiny_net):
    left, right = small_pair()
    with pytest.raises(ModelSettingsError, match="precision"):
        predict(left, right, model=tiny_net, precision="fp8")
    with pytest.raises(ModelSettingsError, match="model"):
        predict(left, right, model="psmnet")
    with pytest.raises(ShapeError):
        predict(left, right[..., :64], model=tiny_net)
    with pytest.raises(ShapeError):
        predict(left.long(), right.long(), model=tiny_net)
    with pytest.raises(ShapeError, match="times_us"):
        predict(left, right, model=tiny_net, times_us=[1])
    with pytest.raises(WeightsError, match="max_disp"):
        predict(left, right, model=tiny_net, max_disp=192)


def test_missing_shipped_weights_says_how_to_train(monkeypatch, tmp_path):
    monkeypatch.setattr(_weights, "WEIGHTS_DIR", tmp_path)
    with pytest.raises(MissingWeightsError, match="hybridstereo train"):
        predict(*small_pair(), model="activeeventnet")


def test_weights_round_trip_and_shipped_lookup(tiny_net, tmp_path, monkeypatch):
    path = save_weights(tiny_net, tmp_path / "activeeventnet.safetensors", metadata={"epoch": 3})
    rebuilt = load_weights(path).eval()
    assert rebuilt.settings == tiny_net.settings
    for k, v in tiny_net.state_dict().items():
        assert torch.equal(v, rebuilt.state_dict()[k]), k
    left, right = small_pair()
    monkeypatch.setattr(_weights, "WEIGHTS_DIR", tmp_path)
    # a network predict loads itself has its BatchNorms folded into the convolutions: equal up to rounding
    assert np.allclose(predict(left, right), predict(left, right, model=tiny_net), atol=1e-4)
    assert np.allclose(predict(left, right, weights=path), predict(left, right, model=tiny_net), atol=1e-4)


def test_corrupted_and_mismatched_files_raise_weights_error(tiny_net, tmp_path):
    path = save_weights(tiny_net, tmp_path / "w.safetensors")
    raw = path.read_bytes()
    truncated = tmp_path / "truncated.safetensors"
    truncated.write_bytes(raw[: len(raw) // 2])
    with pytest.raises(WeightsError, match="not a readable safetensors"):
        load_weights(truncated)
    garbage = tmp_path / "garbage.safetensors"
    garbage.write_bytes(b"\x80\x04 not a safetensors file at all")  # e.g. a pickle
    with pytest.raises(WeightsError):
        load_weights(garbage)
    with pytest.raises(WeightsError, match="other shapes"):
        load_weights(path, ActiveEventNet(max_disp=96))
    with pytest.raises(WeightsError, match="ActiveEventNet weights"):
        load_weights(path, ActiveEventNetPlus(max_disp=48))
    from safetensors.torch import save_file

    foreign = tmp_path / "foreign.safetensors"
    save_file({"w": torch.zeros(2)}, str(foreign))
    with pytest.raises(WeightsError, match="metadata"):
        load_weights(foreign)
    bad_settings = tmp_path / "bad_settings.safetensors"
    save_file({"w": torch.zeros(2)}, str(bad_settings),
              metadata={"format": "hybridstereo", "model": "activeeventnet", "settings": json.dumps({"max_disp": 7})})
    with pytest.raises(WeightsError, match="settings"):
        load_weights(bad_settings)
    with pytest.raises(MissingWeightsError):
        load_weights(tmp_path / "absent.safetensors")


def test_load_network_is_what_predict_runs(tiny_net, tmp_path, monkeypatch):
    from hybridstereo.learned import load_network

    path = save_weights(tiny_net, tmp_path / "activeeventnet.safetensors")
    monkeypatch.setattr(_weights, "WEIGHTS_DIR", tmp_path)
    shipped = load_network("activeeventnet")
    assert type(shipped) is type(tiny_net) and shipped.settings == tiny_net.settings
    assert load_network(tiny_net) is tiny_net and load_network(tiny_net, weights=path) is tiny_net
    with pytest.raises(ModelSettingsError, match="model must be one of"):
        load_network("psmnet")
    with pytest.raises(WeightsError, match="max_disp=192 was asked for"):
        load_network("activeeventnet", max_disp=192)


def test_a_named_model_is_loaded_once_per_state_of_its_weights_file(tiny_net, tmp_path, monkeypatch):
    from hybridstereo.learned import _predict

    loads = []
    real_load = _predict.load_network
    monkeypatch.setattr(_predict, "load_network", lambda *a, **k: loads.append(a) or real_load(*a, **k))
    path = save_weights(tiny_net, tmp_path / "w.safetensors")
    left, right = small_pair(seed=3)
    first = predict(left, right, weights=path, precision="fp32")
    assert torch.equal(predict(left, right, weights=path, precision="fp32"), first) and len(loads) == 1
    # the file rewritten with other weights: read again, and the answers are the new network's
    torch.manual_seed(1)
    other = randomise_batchnorm(ActiveEventNet(max_disp=48), seed=1).eval()
    save_weights(other, path)
    second = predict(left, right, weights=path, precision="fp32")
    assert len(loads) == 2 and not torch.allclose(second, first, atol=1e-3)
    assert torch.allclose(second, predict(left, right, model=other, precision="fp32"), atol=1e-4)
