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


def test_seeded_streaming_equals_the_windowed_network_and_follows_each_seed():
    from hybridstereo.learned import ActiveEventNetPlusSeeded, StreamingActiveEventNetPlusSeeded

    torch.manual_seed(5)
    model = randomise_batchnorm(ActiveEventNetPlusSeeded(max_disp=48, num_bins=3)).eval()
    for p in model.refine.parameters():  # a trained-looking refinement (its residual starts at 0)
        p.data.add_(0.05 * torch.randn_like(p))
    left, right = small_pair(bins=5, height=32, width=208, seed=6)
    seeds = torch.full((5, 1, 32, 208), float("nan"))
    for k in range(5):
        seeds[k, :, ::3, ::5] = 6.0 + 2 * k  # another seed at every bin: the band must follow it
    stream = StreamingActiveEventNetPlusSeeded(model)
    with torch.no_grad():
        for k in range(5):
            disparity, confidence = stream.push(left[:, k], right[:, k], seeds[k])
            first = max(0, k - 2)
            windowed = model(left[:, first:k + 1], right[:, first:k + 1], seeds[k])
            assert stream.cached_bins == min(k + 1, 3)
            torch.testing.assert_close(disparity, windowed[0], atol=1e-4, rtol=0)
            torch.testing.assert_close(confidence, windowed[1], atol=1e-5, rtol=0)
        other = stream.push(left[:, 4], right[:, 4], seeds[0])[0]
        assert (other - disparity).abs().mean() > 1.0  # the band follows the seed it is given
    with pytest.raises(ShapeError, match="reset"):
        stream.push(*small_pair(height=48, width=208), torch.zeros(1, 48, 208))
    with pytest.raises(ShapeError, match="seed"):
        stream.push(left[:, 0], right[:, 0], torch.zeros(1, 16, 208))
    with pytest.raises(ModelSettingsError):
        StreamingActiveEventNetPlusSeeded(ActiveEventNet(max_disp=48))
