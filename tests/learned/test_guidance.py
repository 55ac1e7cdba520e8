"""Guided stereo (Poggi et al. 2019): Gaussian modulation of the cost volume around classical hints."""

import math

import numpy as np
import pytest
import torch

from hybridstereo import ShapeError
from hybridstereo.learned import (ActiveEventNet, ActiveEventNetPlus, GuidanceSettings, ModelSettingsError,
                                  classical_hints, modulate_cost, pool_hints, predict)
from hybridstereo.learned._guidance import PRIOR_FLOOR, output_prior
from hybridstereo.synthetic import blinking_dot_pair

from .conftest import randomise_batchnorm, small_pair


@pytest.fixture(scope="module")
def net():
    torch.manual_seed(0)
    return randomise_batchnorm(ActiveEventNet(max_disp=48)).eval()


@pytest.fixture(scope="module")
def net_plus():
    torch.manual_seed(1)
    return randomise_batchnorm(ActiveEventNetPlus(max_disp=48, num_bins=2)).eval()


def _capture_cost(model):
    """Record the cost volume as the refinement receives it (i.e. after guidance)."""
    seen = []
    handle = model.refine.register_forward_pre_hook(lambda module, args: seen.append(args[0].clone()))
    return seen, handle


def test_hints_none_is_bit_identical(net, net_plus, device):
    net, net_plus = net.to(device), net_plus.to(device)
    left, right = (x.to(device) for x in small_pair())
    with torch.no_grad():
        # the first forward pass of a process may run other oneDNN kernels than the later ones (measured on
        # AMD EPYC, 1 thread: 1.9e-6 px apart), so warm up before asking for identical bits
        net(left, right), net_plus(*(x.to(device) for x in small_pair(bins=2)))
        assert torch.equal(net(left, right), net(left, right, hints=None))
        plain = net(left, right, stages="all")
        for a, b in zip(plain, net(left, right, stages="all", hints=None, guidance=GuidanceSettings())):
            assert torch.equal(a, b)
        assert all(torch.equal(a, b) for a, b in zip(net.disparity_and_confidence(left, right),
                                                       net.disparity_and_confidence(left, right, hints=None)))
        # hints that are all NaN leave every pixel unguided: still exactly the unguided output
        nan = torch.full((1, 64, 128), float("nan"), device=device)
        assert torch.equal(net(left, right), net(left, right, hints=nan))
        lp, rp = (x.to(device) for x in small_pair(bins=2))
        assert torch.equal(net_plus(lp, rp), net_plus(lp, rp, hints=None))
    assert np.array_equal(predict(left.cpu(), right.cpu(), model=net.cpu()),
                          predict(left.cpu(), right.cpu(), model=net, hints=None))


def test_cost_volume_is_modulated_as_the_formula_says(net):
    left, right = small_pair()
    k, c = 10.0, 1.0
    hints = torch.full((1, 64, 128), float("nan"))
    conf = torch.zeros(1, 64, 128)
    # low-res pixel (y=3, x=20): a uniform 4x4 block, hint 29 px (7.25 at 1/4), confidence 0.8
    hints[0, 12:16, 80:84], conf[0, 12:16, 80:84] = 29.0, 0.8
    # low-res pixel (y=10, x=5): 3 of 16 full-res pixels hinted, 2 agree (~40 px) and 1 is an outlier
    hints[0, 40, 20], hints[0, 41, 21], hints[0, 42, 22] = 40.0, 41.0, 12.0
    conf[0, 40, 20], conf[0, 41, 21], conf[0, 42, 22] = 1.0, 0.5, 1.0
    seen, handle = _capture_cost(net)
    try:
        with torch.no_grad():
            net(left, right)
            net(left, right, hints=hints, hint_confidence=conf, guidance=GuidanceSettings(k=k, c=c, where="cost"))
    finally:
        handle.remove()
    raw, guided = seen
    d = np.arange(raw.shape[1])
    # majority rule: 40 and 41 px agree within ±2 px (total confidence 1.5 > 1.0 of the outlier);
    # hint = confidence-weighted mean (40·1 + 41·0.5)/1.5 / 4, validity = 1.5 / 3 valid hints
    cases = {(3, 20): (29.0 / 4, 0.8), (10, 5): ((40.0 + 0.5 * 41.0) / 1.5 / 4, 0.5)}
    for (y, x), (h, v) in cases.items():
        factor = 1 - v + v * k * np.exp(-(d - h) ** 2 / (2 * c * c))
        np.testing.assert_allclose(guided[0, :, y, x].numpy(), raw[0, :, y, x].numpy() * factor, rtol=1e-6, atol=1e-7)
    assert raw[0, 7, 3, 20] > 0 and guided[0, 7, 3, 20] > raw[0, 7, 3, 20]  # amplified near the hint
    # every pixel without a hint is untouched, bit for bit
    mask = torch.ones(16, 32, dtype=torch.bool)
    mask[3, 20] = mask[10, 5] = False
    assert torch.equal(guided[0][:, mask], raw[0][:, mask])


def test_pooling_rules():
    hints = torch.full((1, 4, 8), float("nan"))
    hints[0, 0, 0], hints[0, 1, 1], hints[0, 2, 2], hints[0, 3, 3] = 8.0, 8.8, 9.6, 30.0  # block 0
    hints[0, 1, 5] = 20.0  # block 1: one hint next to the centre
    hints[0, 3, 7] = 60.0  # block 1: a corner hint (farther from the centre)
    hq, v = pool_hints(hints, max_disp=48, pooling="majority")
    # block 0: candidates 2.0, 2.2, 2.4 (support 3), 7.5 (support 1) -> mean of the three, v = 3/4
    assert math.isclose(float(hq[0, 0, 0]), (8.0 + 8.8 + 9.6) / 3 / 4, rel_tol=1e-6) and float(v[0, 0, 0]) == 0.75
    # block 1: 60 px is beyond max_disp = 48, so dropped; 20 px is the only valid hint
    assert math.isclose(float(hq[0, 0, 1]), 5.0) and float(v[0, 0, 1]) == 1.0
    hq, v = pool_hints(hints, max_disp=64, pooling="nearest")
    assert math.isclose(float(hq[0, 0, 0]), 8.8 / 4, rel_tol=1e-6) and float(v[0, 0, 0]) == 1.0  # (1, 1) is nearest the centre
    assert math.isclose(float(hq[0, 0, 1]), 5.0)
    empty, v0 = pool_hints(torch.full((2, 8, 8), float("nan")), max_disp=48)
    assert torch.equal(v0, torch.zeros(2, 2, 2)) and torch.equal(empty, torch.zeros(2, 2, 2))
    # low-confidence hints are dropped by min_confidence
    _, v = pool_hints(hints, torch.full_like(hints, 0.3), max_disp=48, min_confidence=0.5)
    assert float(v.max()) == 0.0


def test_a_hint_raises_the_softmax_probability_at_its_disparity(net):
    """At the cost volume, with the paper's k = 10, c = 1 and v = 1: a hint at disparity d raises the
    softmax probability at d wherever d's score is positive and not smaller than its neighbours' within
    ±2 (the gain there is 10 against ≤ 6.07 at ±1 and ≤ 1.35 at ±2; beyond, the factor is < 1)."""
    left, right = small_pair(seed=3)
    d_full = 24.0  # 6 at 1/4 resolution
    hints = torch.full((1, 64, 128), d_full)
    seen, handle = _capture_cost(net)
    try:
        with torch.no_grad():
            net(left, right)
            net(left, right, hints=hints, guidance=GuidanceSettings(where="cost"))
    finally:
        handle.remove()
    raw, guided = seen
    d = int(d_full / 4)
    window = raw[0, d - 2:d + 3]
    eligible = (raw[0, d] > 0) & (raw[0, d] >= window.amax(dim=0))
    eligible[:, :d] = False  # no match left of column d: the cost is 0 there
    assert int(eligible.sum()) >= 10
    p_raw = torch.softmax(raw[0], dim=0)[d][eligible]
    p_guided = torch.softmax(guided[0], dim=0)[d][eligible]
    assert bool((p_guided > p_raw).all())
    # the hook saw exactly what modulate_cost gives on the unguided cost
    modulated = modulate_cost(raw[:, :, :4, :8], torch.full((1, 4, 8), 6.0), torch.ones(1, 4, 8))
    assert torch.allclose(modulated, guided[:, :, :4, :8], rtol=1e-6)


def test_guidance_reaches_the_output_and_gradients_flow(net_plus, device):
    model = net_plus.to(device)
    left, right = (x.to(device) for x in small_pair(bins=2))
    hints = torch.full((1, 64, 128), 20.0, device=device)
    with torch.no_grad():
        plain = model(left, right)
        guided = model(left, right, hints=hints)
        ref_only = model(left, right, hints=hints, guidance=GuidanceSettings(bins="reference", where="cost"))
        per_bin = model(left, right, hints=hints.unsqueeze(1).expand(1, 2, 64, 128).clone())
    assert not torch.equal(plain, guided) and not torch.equal(guided, ref_only)
    assert torch.allclose(guided, per_bin)  # "all" = the same map given for every bin
    model.train()
    try:
        out = model(left, right, hints=hints, stages="all")
        sum(o.mean() for o in out).backward()
        assert model.features.parameters().__next__().grad is not None
    finally:
        model.zero_grad(set_to_none=True)
        model.eval()


def test_predict_with_hints_pads_them_and_matches_the_model(net):
    left, right = small_pair(height=60, width=120)
    hints = np.full((1, 60, 120), np.nan, dtype=np.float32)
    hints[0, 20:40, 30:90] = 16.0
    conf = np.where(np.isfinite(hints), 0.9, np.nan).astype(np.float32)
    hints_before = hints.copy()
    out = predict(left.numpy(), right.numpy(), model=net, hints=hints, hint_confidence=conf)
    assert out.shape == (1, 60, 120) and out.dtype == np.float32
    assert np.array_equal(hints, hints_before, equal_nan=True)  # the caller's array is not changed
    padded = torch.full((1, 64, 128), float("nan"))
    padded[:, 4:, :120] = torch.from_numpy(hints)
    pconf = torch.full((1, 64, 128), float("nan"))
    pconf[:, 4:, :120] = torch.from_numpy(conf)
    lp = torch.nn.functional.pad(left, (0, 8, 4, 0))
    rp = torch.nn.functional.pad(right, (0, 8, 4, 0))
    with torch.no_grad():
        expected = net(lp, rp, hints=padded, hint_confidence=pconf)[:, 4:, :120]
    assert np.allclose(out, expected.numpy(), atol=1e-6)
    assert not np.allclose(out, predict(left.numpy(), right.numpy(), model=net))
    single = predict(left[0].numpy(), right[0].numpy(), model=net, hints=hints[0], hint_confidence=conf[0])
    assert single.shape == (60, 120) and np.allclose(single, out[0], atol=1e-6)


def test_bad_hints_raise_typed_errors(net, net_plus):
    left, right = small_pair()
    with pytest.raises(ShapeError, match=r"hints: expected shape \(1, 64, 128\)"):
        net(left, right, hints=torch.zeros(1, 32, 128))
    with pytest.raises(ShapeError, match="hints: expected a torch.Tensor"):
        net(left, right, hints=np.zeros((1, 64, 128), np.float32))
    with pytest.raises(ShapeError, match="floating-point"):
        net(left, right, hints=torch.zeros(1, 64, 128, dtype=torch.int64))
    with pytest.raises(ShapeError, match="hint_confidence: given without hints"):
        net(left, right, hint_confidence=torch.ones(1, 64, 128))
    with pytest.raises(ShapeError, match=r"hint_confidence: expected values in \[0, 1\]"):
        net(left, right, hints=torch.zeros(1, 64, 128), hint_confidence=torch.full((1, 64, 128), 2.0))
    with pytest.raises(ModelSettingsError, match="guidance must be a GuidanceSettings"):
        net(left, right, hints=torch.zeros(1, 64, 128), guidance={"k": 10})
    lp, rp = small_pair(bins=2)
    with pytest.raises(ShapeError, match=r"\[B, T, H, W\]"):
        net_plus(lp, rp, hints=torch.zeros(1, 3, 64, 128))
    with pytest.raises(ShapeError, match=r"hints: expected shape \(1, 64, 128\) \[N, H, W\]"):
        predict(left, right, model=net, hints=np.zeros((64, 128), np.float32))
    with pytest.raises(ShapeError, match="hints: expected a float array"):
        predict(left, right, model=net, hints=np.zeros((1, 64, 128), np.int32))
    for bad in ({"k": -1.0}, {"c": 0.0}, {"pooling": "mean"}, {"bins": "last"}, {"min_confidence": 2.0},
                {"k": float("nan")}, {"where": "input"}):
        with pytest.raises(ModelSettingsError):
            GuidanceSettings(**bad)


def test_classical_hints_from_the_pattern_matcher():
    disparity = np.full((64, 128), 6.0, dtype=np.float32)
    left, right, gt = blinking_dot_pair(disparity, duration_us=200_000, dot_density=0.3, rng=2)
    hints, conf = classical_hints(left, right, 200_000, 50_000, max_disp=32, f_mod=60.0)
    assert hints.shape == conf.shape == (64, 128) and hints.dtype == conf.dtype == np.float32
    answered = np.isfinite(hints)
    assert answered.mean() > 0.2 and np.abs(hints[answered] - 6.0).mean() < 0.5
    assert np.all((conf[answered] >= 0) & (conf[answered] <= 1)) and np.all(np.isnan(conf[~answered]))
    batch, bconf = classical_hints(left, right, [150_000, 200_000], 50_000, method="census", max_disp=32)
    assert batch.shape == bconf.shape == (2, 64, 128)
    with pytest.raises(ModelSettingsError, match="method must be one of"):
        classical_hints(left, right, 200_000, 50_000, method="psm")


def test_streaming_with_per_bin_hints_equals_the_windowed_model(net_plus):
    from hybridstereo.learned import StreamingActiveEventNetPlus

    lp, rp = small_pair(bins=2, seed=4)
    hints = torch.full((1, 2, 64, 128), float("nan"))
    hints[:, 0, :32], hints[:, 1, 16:] = 12.0, 20.0
    stream = StreamingActiveEventNetPlus(net_plus)
    with torch.no_grad():
        stream.push(lp[:, 0], rp[:, 0], hints=hints[:, 0])
        out = stream.push(lp[:, 1], rp[:, 1], hints=hints[:, 1])
        windowed = net_plus(lp, rp, hints=hints)
    assert torch.allclose(out, windowed, atol=1e-5)


def test_output_prior_is_the_log_factor():
    hints = torch.full((1, 4, 5), float("nan"))
    conf = torch.zeros(1, 4, 5)
    hints[0, 1, 2], conf[0, 1, 2] = 17.5, 0.6
    hints[0, 3, 0], conf[0, 3, 0] = 60.0, 1.0  # outside max_disp = 48: no hint
    prior = output_prior(hints, conf, max_disp=48, k=10.0, c=1.0)
    assert prior.shape == (1, 48, 4, 5)
    d = np.arange(48)
    factor = 1 - 0.6 + 0.6 * 10.0 * np.exp(-(d - 17.5) ** 2 / (2 * 4.0 ** 2))
    np.testing.assert_allclose(prior[0, :, 1, 2].numpy(), np.log(np.maximum(factor, PRIOR_FLOOR)), rtol=1e-5)
    others = torch.ones(4, 5, dtype=torch.bool)
    others[1, 2] = False
    assert bool((prior[0][:, others] == 0).all())
    # a fully confident hint damps far disparities to the floor, not to zero
    full = output_prior(torch.full((1, 1, 1), 10.0), None, max_disp=48)
    assert float(full.min()) == pytest.approx(math.log(PRIOR_FLOOR))


def test_output_guidance_pulls_hinted_pixels_and_leaves_the_rest_exact(net, net_plus):
    left, right = small_pair(seed=5)
    hints = torch.full((1, 64, 128), float("nan"))
    hints[0, 10:30, 40:100] = 8.0
    hinted = torch.isfinite(hints[0])
    output = GuidanceSettings(where="output")
    with torch.no_grad():
        plain = net(left, right)
        guided = net(left, right, hints=hints, guidance=output)
        both = net(left, right, hints=hints, guidance=GuidanceSettings(where="both"))
        disp, conf = net.disparity_and_confidence(left, right, hints=hints, guidance=output)
    # a confident hint with k = 10 and floor 1e-4 dominates the softmax of an untrained network
    assert float((guided[0][hinted] - 8.0).abs().max()) < 0.5
    assert float((plain[0][hinted] - 8.0).abs().mean()) > 2.0
    assert torch.equal(guided[0][~hinted], plain[0][~hinted])  # the cost was not modulated
    assert not torch.equal(both[0][~hinted], plain[0][~hinted])  # "both" also modulates the cost
    assert torch.equal(disp, guided) and conf.shape == disp.shape
    lp, rp = small_pair(bins=2, seed=6)
    per_bin = torch.stack([torch.full_like(hints, 5.0), hints], dim=1)  # the reference (newest) bin's hints act
    with torch.no_grad():
        plus = net_plus(lp, rp, hints=per_bin, guidance=output)
        plus_plain = net_plus(lp, rp)
    assert float((plus[0][hinted] - 8.0).abs().max()) < 0.5
    assert torch.equal(plus[0][~hinted], plus_plain[0][~hinted])


def test_streaming_with_output_guidance_equals_the_windowed_model(net_plus):
    from hybridstereo.learned import StreamingActiveEventNetPlus

    lp, rp = small_pair(bins=2, seed=7)
    hints = torch.full((1, 2, 64, 128), float("nan"))
    hints[:, 0, :32], hints[:, 1, 16:] = 12.0, 20.0
    guidance = GuidanceSettings(where="both")
    stream = StreamingActiveEventNetPlus(net_plus)
    with torch.no_grad():
        stream.push(lp[:, 0], rp[:, 0], hints=hints[:, 0], guidance=guidance)
        out = stream.push(lp[:, 1], rp[:, 1], hints=hints[:, 1], guidance=guidance)
        windowed = net_plus(lp, rp, hints=hints, guidance=guidance)
    assert torch.allclose(out, windowed, atol=1e-4)
