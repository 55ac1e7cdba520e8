"""The fused CPU regression head equals upsampling + soft-argmin (and the float64 softmax formula)."""

import pytest
import torch
import torch.nn.functional as F

from hybridstereo.learned import ActiveEventNet
from hybridstereo.learned._aggregation import linear_upsample_matrix, soft_argmin, upsample_cost
from hybridstereo.learned._fused_regression import fused_soft_argmin_x4

from .conftest import small_pair


def _float64_soft_argmin(cost, size):
    """Trilinear upsampling (``F.interpolate`` on a 5-D volume) and softmax in float64."""
    n = cost.shape[1]
    logits = F.interpolate(cost.double()[:, None], size=(4 * n, *size), mode="trilinear", align_corners=False)[:, 0]
    prob = torch.softmax(logits, dim=1)
    d = torch.arange(4 * n, dtype=torch.float64).reshape(1, -1, 1, 1)
    return (prob * d).sum(1), prob.amax(1)


@pytest.mark.parametrize("batch, num_disp, low, size, scale", [
    (1, 48, (17, 22), (68, 88), 1.0),
    (2, 12, (16, 32), (64, 128), 5.0),
    (1, 24, (9, 13), (36, 52), 30.0),
    (1, 3, (4, 4), (16, 16), 2.0),
])
def test_fused_head_equals_the_softmax_formula_and_the_unfused_head(batch, num_disp, low, size, scale):
    gen = torch.Generator().manual_seed(num_disp)
    cost = torch.randn(batch, num_disp, *low, generator=gen) * scale
    knots = F.interpolate(cost, size=size, mode="bilinear", align_corners=False)
    disparity, peak = fused_soft_argmin_x4(knots)
    assert disparity.shape == peak.shape == (batch, *size) and disparity.dtype == peak.dtype == torch.float32
    want_d, want_p = _float64_soft_argmin(cost, size)
    assert (disparity.double() - want_d).abs().max() < 2e-4 * max(scale, 1.0)
    assert ((peak.double() - want_p).abs() / want_p).max() < 1e-4
    unfused_d, unfused_p = soft_argmin(upsample_cost(cost, linear_upsample_matrix(num_disp, 4 * num_disp), size))
    assert (disparity - unfused_d).abs().max() < 2e-3 * max(scale, 1.0)


def test_fused_head_is_finite_for_extreme_logits():
    cost = torch.zeros(1, 8, 4, 4)
    cost[0, 3] = 1e4  # one-hot far beyond float32 exp range
    cost[0, 5] = -1e4
    disparity, peak = fused_soft_argmin_x4(F.interpolate(cost, size=(16, 16), mode="bilinear", align_corners=False))
    assert torch.isfinite(disparity).all() and torch.isfinite(peak).all()
    # logits peak on the knot at d' = 3: the two sampled planes nearest it (d = 13, 14) share the mass
    assert torch.allclose(disparity, torch.full_like(disparity, 13.5), atol=1e-3)
    assert torch.allclose(peak, torch.full_like(peak, 0.5), atol=1e-3)


def test_fused_head_passes_non_finite_pixels_on_as_nan():
    cost = torch.randn(1, 6, 8, 8, generator=torch.Generator().manual_seed(1))
    knots = F.interpolate(cost, size=(32, 32), mode="bilinear", align_corners=False)
    clean_d, _ = fused_soft_argmin_x4(knots)
    knots[0, 2, 5, 7] = float("nan")
    knots[0, 4, 9, 9] = float("inf")
    disparity, peak = fused_soft_argmin_x4(knots)
    bad = torch.zeros(1, 32, 32, dtype=torch.bool)
    bad[0, 5, 7] = bad[0, 9, 9] = True
    assert torch.isnan(disparity[bad]).all() and torch.isnan(peak[bad]).all()
    assert torch.equal(disparity[~bad], clean_d[~bad])


def test_network_inference_takes_the_fused_head_with_the_training_outputs():
    torch.manual_seed(0)
    model = ActiveEventNet(max_disp=48).eval()
    left, right = small_pair()
    with torch.no_grad():
        fused = model(left, right)
    unfused = model(left, right).detach()  # autograd recording: the two-step head
    assert not torch.equal(fused, unfused)  # two code paths ...
    assert (fused - unfused).abs().max() < 1e-3  # ... one result
