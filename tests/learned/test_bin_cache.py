"""predict keeps the seeded network's per-bin features between calls: the network's own maps, fewer feature passes."""

import pytest
import torch

from hybridstereo.learned import ActiveEventNetPlusSeeded, clear_feature_cache, predict
from hybridstereo.learned._bin_cache import bin_feature_cache

from .conftest import randomise_batchnorm

T, H, W = 3, 64, 128


def _net(seed=0):
    torch.manual_seed(seed)
    net = randomise_batchnorm(ActiveEventNetPlusSeeded(max_disp=48, num_bins=T)).eval()
    for layer in (net.refine.context, net.refine.residual):  # zero at initialisation: make them matter
        torch.nn.init.normal_(layer.weight, std=0.05)
    return net


def _windows(labels=4, seed=1):
    """Left/right windows ``[labels, T, 3, H, W]`` of labels one bin apart, and a seed per label."""
    g = torch.Generator().manual_seed(seed)
    left = torch.randn(labels + T - 1, 3, H, W, generator=g)
    right = torch.roll(left, shifts=-6, dims=-1) + 0.1 * torch.randn(left.shape, generator=g)
    seed_maps = torch.full((labels, H, W), float("nan"))
    seed_maps[:, ::3, ::2] = 6.0 + 4 * torch.rand(labels, len(range(0, H, 3)), len(range(0, W, 2)), generator=g)
    return (torch.stack([left[i:i + T] for i in range(labels)]), torch.stack([right[i:i + T] for i in range(labels)]),
            seed_maps)


def _direct(net, left, right, seed):
    with torch.no_grad():
        return net(left, right, seed)[0]


def test_one_call_per_label_computes_one_new_bin_each_and_gives_the_networks_maps():
    net = _net()
    left, right, seed = _windows()
    reference = _direct(net, left, right, seed)
    cache = bin_feature_cache(net, "torch", "fp32")
    per_call = [predict(left[i], right[i], model=net, hints=seed[i], runtime="torch", precision="fp32")
                for i in range(4)]
    assert (cache.misses, cache.hits) == (T + 3, 3 * (T - 1))  # after the first label, one new bin pair each
    for i in range(4):
        assert (per_call[i] - reference[i]).abs().max() < 1e-4
    assert (reference[0] - seed[0].nan_to_num(0)).abs().mean() > 0.1  # the network changes its seed
    # the same windows in one call: every bin pair is still held (2·T), none computed again
    together = predict(left, right, model=net, hints=seed, runtime="torch", precision="fp32")
    assert cache.misses == T + 3 and len(cache) <= 2 * T
    assert (together - reference).abs().max() < 1e-4


def test_other_bins_and_changed_weights_are_never_answered_from_the_cache():
    net = _net(seed=2)
    left, right, seed = _windows(seed=3)
    predict(left, right, model=net, hints=seed, runtime="torch", precision="fp32")
    cache = bin_feature_cache(net, "torch", "fp32")
    misses = cache.misses
    # another recording at the same size: the same maps as the network gives it, every bin computed
    other_left, other_right, _ = _windows(seed=4)
    other = predict(other_left, other_right, model=net, hints=seed, runtime="torch", precision="fp32")
    assert cache.misses == misses + T + 3
    assert (other - _direct(net, other_left, other_right, seed)).abs().max() < 1e-4
    # the features' weights change in place (as a training step does): the cache starts again
    stale = cache.get(other_left[-1, -1], other_right[-1, -1])[0]  # held: the newest bin pair
    g = torch.Generator().manual_seed(7)
    with torch.no_grad():
        for p in net.features.parameters():
            p.add_(0.3 * p.abs().mean() * torch.randn(p.shape, generator=g))
    misses = cache.misses
    after = predict(other_left, other_right, model=net, hints=seed, runtime="torch", precision="fp32")
    assert cache.misses == misses + T + 3
    assert (after - _direct(net, other_left, other_right, seed)).abs().max() < 1e-4
    with torch.no_grad():
        fresh = net.encode_bin(other_left[-1, -1:], other_right[-1, -1:])[0]
    assert (cache.get(other_left[-1, -1], other_right[-1, -1])[0] - fresh).abs().max() < 1e-5
    assert (stale - fresh).abs().max() > 0.1
    assert not torch.equal(after, other)


def test_onnxruntime_keeps_its_own_bin_features_and_gives_torchs_maps(tmp_path, monkeypatch):
    pytest.importorskip("onnxruntime")
    monkeypatch.setenv("HYBRIDSTEREO_CACHE_DIR", str(tmp_path / "cache"))
    net = _net(seed=5)
    left, right, seed = _windows(seed=6)
    reference = _direct(net, left, right, seed)
    per_call = [predict(left[i], right[i], model=net, hints=seed[i], runtime="onnxruntime") for i in range(4)]
    cache = bin_feature_cache(net, "onnxruntime", "fp32")
    assert (cache.misses, cache.hits) == (T + 3, 3 * (T - 1))
    assert bin_feature_cache(net, "torch", "fp32").misses == 0  # the runtimes do not share features
    for i in range(4):
        assert (per_call[i] - reference[i]).abs().max() < 1e-3
    parts = sorted(p.name.rsplit("-", 1)[-1] for p in (tmp_path / "cache" / "onnx").glob("*.onnx"))
    assert parts == ["decode.onnx", "features.onnx"]


def test_consecutive_calls_on_event_streams_reuse_the_shared_bins():
    from hybridstereo.synthetic import blinking_dot_pair, slanted_plane_disparity

    disparity = slanted_plane_disparity(64, 160, d0=8.0, dx=0.02, dy=0.0)
    left, right, _ = blinking_dot_pair(disparity, duration_us=600_000, f_mod_hz=60.0, dot_density=0.05,
                                       noise_hz=2.0, rng=2)
    net = _net(seed=8)
    times = [500_000, 550_000, 600_000]
    alone = [predict(left, right, model=net, times_us=t, window_us=50_000, f_mod=60.0, runtime="torch",
                     precision="fp32") for t in times]
    cache = bin_feature_cache(net, "torch", "fp32")
    # each bin's image is rebuilt from each call's own slice of the streams, and it is found again
    assert (cache.misses, cache.hits) == (T + 2, 2 * (T - 1))
    clear_feature_cache(net)
    together = predict(left, right, model=net, times_us=times, window_us=50_000, f_mod=60.0, runtime="torch",
                       precision="fp32")
    assert bin_feature_cache(net, "torch", "fp32").misses == T + 2
    for k in range(3):
        assert abs(together[k] - alone[k]).max() < 1e-4
