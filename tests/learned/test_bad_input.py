"""Issue 14 networks: bad predict inputs and absurd weights settings raise typed errors before any work."""

import json
import subprocess
import sys

import pytest
import torch

from hybridstereo import EventStream, ShapeError
from hybridstereo.learned import ActiveEventNet, ModelSettingsError, WeightsError, load_weights, predict
from hybridstereo.learned._settings import ActiveEventNetPlusSettings, ActiveEventNetSettings

from ..conftest import PEAK_KIB
from .conftest import small_pair


@pytest.fixture(scope="module")
def tiny_net():
    torch.manual_seed(0)
    return ActiveEventNet(max_disp=48).eval()


@pytest.mark.parametrize("shape", [(0, 3, 64, 128), (1, 3, 0, 128), (1, 3, 64, 0)])
def test_zero_size_input(tiny_net, shape):
    with pytest.raises(ShapeError, match="left: empty input"):
        predict(torch.zeros(shape), torch.zeros(shape), model=tiny_net, precision="fp32")


@pytest.mark.parametrize("value", [float("nan"), float("inf")])
def test_non_finite_input(tiny_net, value):
    left, right = small_pair()
    right[0, 1, 5, 7] = value
    with pytest.raises(ShapeError, match=r"right: value (nan|inf) at index \(0, 1, 5, 7\)"):
        predict(left, right, model=tiny_net, precision="fp32")


@pytest.mark.parametrize("batch_size", [0, -1, 1.5, True, "4"])
def test_batch_size(tiny_net, batch_size):
    left, right = small_pair()
    with pytest.raises(ModelSettingsError, match="batch_size must be a positive integer"):
        predict(left, right, model=tiny_net, precision="fp32", batch_size=batch_size)


@pytest.mark.parametrize("device", ["gpu", "", 42, "meta", "CPU"] + ([] if torch.cuda.is_available() else ["cuda"]))
def test_bad_or_unavailable_device(tiny_net, device):
    left, right = small_pair()
    with pytest.raises(ModelSettingsError, match="device"):
        predict(left, right, model=tiny_net, precision="fp32", device=device)


def test_streams_of_different_sensors_and_empty_times(tiny_net):
    a = EventStream.from_arrays(x=[1], y=[1], t=[10], p=[1], width=128, height=64)
    b = EventStream.from_arrays(x=[1], y=[1], t=[10], p=[1], width=130, height=64)
    with pytest.raises(ShapeError, match="right: sensor 130x64 differs from left's 128x64"):
        predict(a, b, model=tiny_net, precision="fp32", times_us=[100], window_us=100)
    with pytest.raises(ShapeError, match="times_us: empty"):
        predict(a, a, model=tiny_net, precision="fp32", times_us=[], window_us=100)


@pytest.mark.parametrize("cls, settings", [
    (ActiveEventNetSettings, {"max_disp": 4_000_000}), (ActiveEventNetSettings, {"in_channels": 10**9}),
    (ActiveEventNetSettings, {"disparity_chunk": 10**9}), (ActiveEventNetPlusSettings, {"num_bins": 10**6}),
    (ActiveEventNetPlusSettings, {"hidden_channels": 10**9}),
])
def test_settings_are_bounded(cls, settings):
    with pytest.raises(ModelSettingsError, match="must be at most"):
        cls(**settings)


def test_absurd_settings_in_a_weights_file_fail_before_building(tmp_path):
    from safetensors.torch import save_file

    path = tmp_path / "w.safetensors"
    save_file({"w": torch.zeros(2)}, str(path), metadata={
        "format": "hybridstereo", "model": "activeeventnet", "settings": json.dumps({"max_disp": 4_000_000})})
    code = ("import sys\nfrom hybridstereo.learned import WeightsError, load_weights\n"
            "try:\n    load_weights(sys.argv[1])\nexcept WeightsError as exc:\n    print('WeightsError', exc)\n"
            + PEAK_KIB)
    out = subprocess.run([sys.executable, "-c", code, str(path)], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    assert "WeightsError" in out.stdout and "max_disp must be at most 1024" in out.stdout
    assert int(out.stdout.split()[-1]) * 1024 < 1 << 30
    with pytest.raises(WeightsError, match="max_disp must be at most"):
        load_weights(path)
