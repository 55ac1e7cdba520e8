"""Streaming ActiveEventNet+ equals the windowed causal model; bounded cache; centred window."""

import pytest
import torch

from hybridstereo import ShapeError
from hybridstereo.learned import ActiveEventNet, ActiveEventNetPlus, ModelSettingsError, StreamingActiveEventNetPlus

from .conftest import randomise_batchnorm, small_pair


@pytest.mark.parametrize("cell", ["etc", "convlstm"])
def test_streaming_equals_windowed_causal_model(cell):
    torch.manual_seed(0)
    model = randomise_batchnorm(ActiveEventNetPlus(max_disp=48, temporal_cell=cell)).eval()
    left, right = small_pair(bins=5, height=32, width=64, seed=1)
    stream = StreamingActiveEventNetPlus(model)
    with torch.no_grad():
        for k in range(5):
            out = stream.push(left[:, k], right[:, k])
            first = max(0, k - 2)
            windowed = model(left[:, first:k + 1], right[:, first:k + 1])
            assert stream.cached_bins == min(k + 1, 3)
            assert torch.allclose(out, windowed, atol=1e-5, rtol=0), k


def test_centred_streaming_lags_and_matches():
    torch.manual_seed(2)
    model = randomise_batchnorm(ActiveEventNetPlus(max_disp=48, window="centred", bidirectional=True)).eval()
    left, right = small_pair(bins=4, height=32, width=64, seed=3)
    stream = StreamingActiveEventNetPlus(model)
    assert stream.lag_bins == 1
    outs = [stream.push(left[:, k], right[:, k]) for k in range(4)]
    assert outs[0] is None and outs[1] is None
    with torch.no_grad():
        for k in (2, 3):
            assert torch.allclose(outs[k], model(left[:, k - 2:k + 1], right[:, k - 2:k + 1]), atol=1e-5, rtol=0)


def test_reset_and_shape_change():
    model = ActiveEventNetPlus(max_disp=48).eval()
    stream = StreamingActiveEventNetPlus(model)
    left, right = small_pair(height=32, width=64)
    stream.push(left, right)
    with pytest.raises(ShapeError, match="reset"):
        stream.push(*small_pair(height=48, width=64))
    stream.reset()
    assert stream.cached_bins == 0
    assert stream.push(*small_pair(height=48, width=64)).shape == (1, 48, 64)
    with pytest.raises(ModelSettingsError):
        StreamingActiveEventNetPlus(ActiveEventNet(max_disp=48))
