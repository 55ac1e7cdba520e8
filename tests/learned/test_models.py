"""ActiveEventNet / ActiveEventNet+: parameter counts, batched == loop, shapes, errors, gradients."""

import pytest
import torch
import torch.nn.functional as F

from hybridstereo import ShapeError
from hybridstereo.learned import (COST_VOLUMES, ActiveEventNet, ActiveEventNetPlus, ActiveEventNetSettings,
                                  CostVolume, ModelSettingsError)
from hybridstereo.learned._aggregation import linear_upsample_matrix, upsample_cost

from ..conftest import requires_bf16
from .conftest import randomise_batchnorm, small_pair


def test_parameter_counts_match_the_paper():
    model = ActiveEventNet()
    total = sum(p.numel() for p in model.parameters())
    unused = sum(p.numel() for p in model.heads.classifiers[:3].parameters())
    print(f"ActiveEventNet parameters: {total / 1e6:.3f} M total, {(total - unused) / 1e6:.3f} M at inference")
    assert abs(total - 2.35e6) < 0.01e6
    assert abs(total - unused - 2.23e6) < 0.01e6
    plus = ActiveEventNetPlus()
    print(f"ActiveEventNet+ parameters: {sum(p.numel() for p in plus.parameters()) / 1e6:.3f} M")
    assert plus.temporal.cell.hidden_channels == 22  # ⌊0.95 · 24⌋ as in the public code


def test_widths_derive_from_max_disp():
    model = ActiveEventNet(max_disp=96)
    assert model.refine.dres0[0].conv[0].in_channels == 24
    assert model.hourglasses[0].encoder[2].conv[-1].num_features == 96
    assert model.heads.upsample.shape == (96, 24)


@pytest.mark.parametrize("kind", COST_VOLUMES)
def test_batched_cost_volume_equals_reference_loop(kind):
    torch.manual_seed(0)
    batched = randomise_batchnorm(CostVolume(12, kind=kind)).eval()
    loop = CostVolume(12, kind=kind, reference_loop=True)
    loop.load_state_dict(batched.state_dict())
    loop.eval()
    left, right = small_pair(batch=2, channels=32, height=16, width=32)
    with torch.no_grad():
        a, b = batched(left, right), loop(left, right)
        cl = [t.contiguous(memory_format=torch.channels_last) for t in (left, right)]
        channels_last = batched(*cl)
    with_grad = batched(left, right)  # autograd-friendly construction (no out= buffers)
    assert a.shape == (2, 12, 16, 32)
    assert torch.allclose(a, b, atol=1e-5, rtol=0)
    assert torch.allclose(channels_last, b, atol=1e-5, rtol=0)
    assert torch.allclose(with_grad, b, atol=1e-5, rtol=0)
    assert torch.count_nonzero(a[:, 5, :, :5]) == 0  # no match exists left of column d
    assert a.abs().max() > 0.01


def test_chunked_cost_volume_equals_unchunked():
    torch.manual_seed(1)
    full = randomise_batchnorm(CostVolume(12)).eval()
    chunked = CostVolume(12, disparity_chunk=5)
    chunked.load_state_dict(full.state_dict())
    chunked.eval()
    left, right = small_pair(channels=32, height=16, width=32)
    with torch.no_grad():
        assert torch.allclose(full(left, right), chunked(left, right), atol=1e-6, rtol=0)


def test_correlation_peaks_at_the_known_shift():
    # right pixel (x - d) sees left pixel x: right = left shifted left by 3 columns
    left = torch.randn(1, 32, 8, 32, generator=torch.Generator().manual_seed(2))
    right = torch.zeros_like(left)
    right[..., :-3] = left[..., 3:]
    cost = CostVolume(8, kind="correlation")(left, right)
    assert (cost[0, :, :, 8:].argmax(dim=0) == 3).all()


def test_full_model_batched_equals_loop_within_1e4_px():
    torch.manual_seed(3)
    model = randomise_batchnorm(ActiveEventNet(max_disp=48)).eval()
    reference = ActiveEventNet(max_disp=48, reference_loop=True)
    reference.load_state_dict(model.state_dict())
    reference.eval()
    left, right = small_pair()
    with torch.no_grad():
        assert (model(left, right) - reference(left, right)).abs().max() < 1e-4


def test_separable_upsample_equals_trilinear():
    cost = torch.randn(2, 12, 16, 32, generator=torch.Generator().manual_seed(4))
    ours = upsample_cost(cost, linear_upsample_matrix(12, 48), (64, 128))
    torch_ref = F.interpolate(cost[:, None], (48, 64, 128), mode="trilinear", align_corners=False)[:, 0]
    assert torch.allclose(ours, torch_ref, atol=1e-5, rtol=0)


def test_forward_output_does_not_depend_on_mode_and_stages_are_explicit():
    model = ActiveEventNet(max_disp=48)
    left, right = small_pair()
    for train in (True, False):
        model.train(train)
        with torch.no_grad():
            last = model(left, right)
            every = model(left, right, stages="all")
        assert isinstance(last, torch.Tensor) and last.shape == (1, 64, 128)
        assert isinstance(every, list) and len(every) == 4 and all(d.shape == (1, 64, 128) for d in every)
    model.eval()
    with torch.no_grad():
        assert torch.equal(model(left, right), model(left, right, stages="all")[-1])
        disp, conf = model.disparity_and_confidence(left, right)
    assert disp.shape == conf.shape == (1, 64, 128)
    assert ((conf > 0) & (conf <= 1)).all()
    assert ((disp >= 0) & (disp <= 47)).all()


def test_inputs_are_not_mutated():
    model = ActiveEventNet(max_disp=48).eval()
    left, right = small_pair()
    l0, r0 = left.clone(), right.clone()
    with torch.no_grad():
        model(left, right)
    assert torch.equal(left, l0) and torch.equal(right, r0)


def test_gradients_reach_every_parameter():
    model = ActiveEventNet(max_disp=48)
    left, right = small_pair(batch=2)
    loss = sum(d.mean() for d in model(left, right, stages="all"))
    loss.backward()
    for name, p in model.named_parameters():
        assert p.grad is not None and torch.isfinite(p.grad).all(), name


@pytest.mark.parametrize("bad, message", [
    (lambda l, r: (l[0], r[0]), "expected \\[B, C, H, W\\]"),
    (lambda l, r: (l[..., :60, :], r[..., :60, :]), "multiples of 16"),
    (lambda l, r: (l, r[..., :112]), "same shape"),
    (lambda l, r: (l[:, :2], r[:, :2]), "in_channels"),
    (lambda l, r: (l[..., :32], r[..., :32]), "W/4"),
    (lambda l, r: (l.long(), r.long()), "floating-point"),
])
def test_bad_inputs_raise_shape_error(bad, message):
    model = ActiveEventNet(max_disp=48)
    with pytest.raises(ShapeError, match=message):
        model(*bad(*small_pair()))


@pytest.mark.parametrize("kwargs", [dict(max_disp=50), dict(max_disp=0), dict(cost_volume="sad"), dict(conv="dense"),
                                    dict(in_channels=0), dict(reference_loop=1)])
def test_bad_settings_raise(kwargs):
    with pytest.raises(ModelSettingsError):
        ActiveEventNet(**kwargs)


def test_settings_object_and_overrides():
    settings = ActiveEventNetSettings(max_disp=48, cost_volume="concat")
    model = ActiveEventNet(settings, conv="standard")
    assert model.settings == ActiveEventNetSettings(max_disp=48, cost_volume="concat", conv="standard")
    with pytest.raises(ModelSettingsError):
        ActiveEventNet(stages="all")
    with pytest.raises(ModelSettingsError, match="stages"):
        model(*small_pair(), stages="first")


def test_standard_conv_variant_runs_and_is_larger():
    model = ActiveEventNet(max_disp=48, conv="standard").eval()
    with torch.no_grad():
        assert model(*small_pair()).shape == (1, 64, 128)
    mobile = sum(p.numel() for p in ActiveEventNet(max_disp=48).parameters())
    assert sum(p.numel() for p in model.parameters()) > 2 * mobile


def test_other_representations_through_in_channels():
    model = ActiveEventNet(max_disp=48, in_channels=5).eval()
    with torch.no_grad():
        assert model(*small_pair(channels=5)).shape == (1, 64, 128)


@pytest.mark.parametrize("cell", ["etc", "etc_two_gate", "convgru", "convlstm"])
@pytest.mark.parametrize("bidirectional", [False, True])
def test_plus_shapes_and_gradients(cell, bidirectional):
    model = ActiveEventNetPlus(max_disp=48, temporal_cell=cell, bidirectional=bidirectional)
    left, right = small_pair(bins=3)
    stages = model(left, right, stages="all")
    assert len(stages) == 4 and all(s.shape == (1, 64, 128) for s in stages)
    sum(s.mean() for s in stages).backward()
    for name, p in model.named_parameters():
        assert p.grad is not None, name


def test_plus_centred_window_needs_num_bins_and_uses_the_middle_bin():
    model = ActiveEventNetPlus(max_disp=48, window="centred", num_bins=3).eval()
    with pytest.raises(ShapeError, match="centred"):
        model(*small_pair(bins=2))
    assert model.settings.reference_bin == 1
    assert ActiveEventNetPlus(max_disp=48).settings.reference_bin == 2


def test_etc_cell_known_answer():
    model = ActiveEventNetPlus(max_disp=48, hidden_channels=4)
    cell = model.temporal.cell
    x = torch.randn(1, 12, 2, 2, generator=torch.Generator().manual_seed(5))
    (h,) = cell(x, cell.initial_state(x))
    xh = torch.cat((x, torch.zeros(1, 4, 2, 2)), dim=1)
    expected = torch.sigmoid(cell.gate(xh)) * torch.relu(cell.candidate(xh))
    assert torch.allclose(h, expected)


def test_folded_batchnorm_gives_the_same_output():
    from hybridstereo.learned import ActiveEventNetPlus, fold_batchnorm, fuse_activations
    from hybridstereo.learned._inference import FusedConvActivation
    from hybridstereo.learned._fusion import ActiveEventNetPlusFusion

    from .conftest import randomise_batchnorm, small_pair

    torch.manual_seed(3)
    left, right = small_pair(seed=8)
    lp, rp = small_pair(bins=2, seed=9)
    for net, inputs in ((ActiveEventNet(max_disp=48), (left, right)),
                        (ActiveEventNetPlus(max_disp=48, num_bins=2), (lp, rp)),
                        (ActiveEventNetPlusFusion(max_disp=48, num_bins=2), (lp, rp))):
        net = randomise_batchnorm(net).eval()
        with torch.no_grad():
            plain = net(*inputs)
            n_bn = sum(isinstance(m, torch.nn.BatchNorm2d) for m in net.modules())
            folded = fold_batchnorm(net)(*inputs)
            fused = fuse_activations(net)(*inputs)
        left_bn = sum(isinstance(m, torch.nn.BatchNorm2d) for m in net.modules())
        assert left_bn < n_bn / 4  # nearly every BatchNorm follows a convolution in a Sequential
        assert sum(isinstance(m, FusedConvActivation) for m in net.modules()) > 20
        assert torch.allclose(plain, folded, atol=1e-3), float((plain - folded).abs().max())
        assert torch.allclose(plain, fused, atol=1e-3), float((plain - fused).abs().max())
    for rewrite in (fold_batchnorm, fuse_activations):
        with pytest.raises(ModelSettingsError, match="training mode"):
            rewrite(ActiveEventNet(max_disp=48))


def test_prepared_networks_run_channels_last_and_answer_as_before():
    from hybridstereo.learned import ActiveEventNetPlus, ActiveEventNetPlusSeeded, prepare_for_inference

    from .conftest import randomise_batchnorm, small_pair

    torch.manual_seed(4)
    left, right = small_pair(seed=10)
    lp, rp = small_pair(bins=2, seed=11)
    seed = torch.full((1, 64, 128), 9.0)
    seed[:, :, :40] = float("nan")
    for net, inputs, extra in ((ActiveEventNet(max_disp=48), (left, right), {}),
                               (ActiveEventNetPlus(max_disp=48, num_bins=2), (lp, rp), {}),
                               (ActiveEventNetPlusSeeded(max_disp=48, num_bins=2), (lp, rp), {"seed": seed})):
        net = randomise_batchnorm(net).eval()
        layouts = []  # is each features output channels-last?
        hook = net.features.register_forward_hook(
            lambda m, args, out: layouts.append(out.is_contiguous(memory_format=torch.channels_last)))
        with torch.no_grad():
            plain = net(*inputs, **extra)
            n_plain = len(layouts)
            prepared = prepare_for_inference(net)(*inputs, **extra)
        hook.remove()
        if isinstance(net, ActiveEventNetPlusSeeded):  # its two heads became one convolution: both answers hold
            assert net.refine.heads is not None
            torch.testing.assert_close(prepared[1], plain[1], atol=1e-4, rtol=0)
        plain, prepared = (x[0] if isinstance(x, tuple) else x for x in (plain, prepared))
        assert torch.allclose(plain, prepared, atol=1e-3), float((plain - prepared).abs().max())
        assert not any(layouts[:n_plain]) and all(layouts[n_plain:]), layouts
        weights = [p for p in net.parameters() if p.ndim == 4 and p.shape[-1] > 1]
        assert weights and all(p.is_contiguous(memory_format=torch.channels_last) for p in weights)



@requires_bf16
def test_fused_network_runs_in_bf16():
    from hybridstereo.learned import fuse_activations

    from .conftest import randomise_batchnorm, small_pair

    torch.manual_seed(3)
    net = randomise_batchnorm(ActiveEventNet(max_disp=48)).eval()
    left, right = small_pair(seed=8)
    with torch.no_grad():
        plain = net(left, right)
        fuse_activations(net)
        with torch.autocast("cpu", dtype=torch.bfloat16):
            fused_bf16 = net(left, right)
    assert float((plain - fused_bf16).abs().mean()) < 0.5  # bf16 through the fused path still works


def test_soft_argmin_equals_the_softmax_formula():
    from hybridstereo.learned._aggregation import soft_argmin

    cost = torch.randn(2, 40, 5, 7, dtype=torch.float64) * 4
    prob = torch.softmax(cost, dim=1)
    disparity, peak = soft_argmin(cost.to(torch.bfloat16))
    assert disparity.dtype == peak.dtype == torch.float32
    disparity, peak = soft_argmin(cost)
    d = torch.arange(40, dtype=torch.float64).reshape(1, -1, 1, 1)
    assert torch.allclose(disparity.double(), (prob * d).sum(1), atol=1e-4)
    assert torch.allclose(peak.double(), prob.amax(1), atol=1e-6)


def test_channel_concatenation_of_channels_last_tensors_equals_torch_cat():
    from hybridstereo.learned._inference import cat_channels

    torch.manual_seed(6)
    a, b = torch.randn(2, 5, 7, 9), torch.randn(2, 3, 7, 9)
    expected = torch.cat((a, b), dim=1)
    cl = [x.contiguous(memory_format=torch.channels_last) for x in (a, b)]
    joined = cat_channels(cl)
    assert torch.equal(joined, expected) and joined.is_contiguous(memory_format=torch.channels_last)
    mixed = cat_channels((cl[0], b))  # not all channels-last: torch.cat's own path
    assert torch.equal(mixed, expected)
