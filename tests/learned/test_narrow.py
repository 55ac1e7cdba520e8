"""Narrowing the seeded network's U-Net: the channels it keeps compute what they computed in the wide one."""

import pytest
import torch

from hybridstereo.learned import ActiveEventNetPlusSeeded, ModelSettingsError, save_weights
from hybridstereo.learned._narrow import _LAYERS, _group_sizes, narrow_refinement, refinement_width
from hybridstereo.learned._weights import transfer_weights

H, W = 64, 128


def _wide_network_with_dead_channels(width=8, dead_share=4):
    """A seeded network with random U-Net weights where a quarter of every channel group outputs exactly 0."""
    torch.manual_seed(0)
    net = ActiveEventNetPlusSeeded(max_disp=48, num_bins=2, refine_width=width)
    state = net.state_dict()
    g = torch.Generator().manual_seed(1)
    for key, value in state.items():
        if key.startswith("refine.") and value.dtype.is_floating_point and not key.endswith("running_var"):
            value.copy_(torch.randn(value.shape, generator=g) * 0.3)
    sizes = _group_sizes(width)
    dead = {group: torch.randperm(n, generator=g)[: n // dead_share] for group, n in sizes.items()}
    for conv, (norm, group, _) in _LAYERS.items():
        if group in dead:  # γ = β = 0 before a ReLU (or a zero row of the 1×1 context conv): the channel is 0
            owner = f"refine.{norm}" if norm is not None else f"refine.{conv}"
            state[f"{owner}.weight"][dead[group]] = 0
            state[f"{owner}.bias"][dead[group]] = 0
    net.load_state_dict(state)
    return net.eval()


def _inputs():
    torch.manual_seed(2)
    left, right = torch.rand(1, 2, 3, H, W), torch.rand(1, 2, 3, H, W)
    seed = torch.full((1, H, W), float("nan"))
    seed[:, ::4, ::4] = 10.0
    return left, right, seed


def test_narrowing_keeps_the_live_channels_and_the_answer():
    wide = _wide_network_with_dead_channels(width=8)
    narrow = ActiveEventNetPlusSeeded(max_disp=48, num_bins=2, refine_width=6)
    narrow.load_state_dict(narrow_refinement(wide.state_dict(), 6))
    narrow.eval()
    left, right, seed = _inputs()
    with torch.no_grad():
        (d_wide, c_wide), (d_narrow, c_narrow) = wide(left, right, seed), narrow(left, right, seed)
        residual = d_wide - ActiveEventNetPlusSeeded(max_disp=48, num_bins=2, refine_width=8).eval()(left, right, seed)[0]
    assert residual.abs().mean() > 0.05  # the U-Net does change the answer, so equality below means something
    torch.testing.assert_close(d_narrow, d_wide, atol=1e-4, rtol=0)
    torch.testing.assert_close(c_narrow, c_wide, atol=1e-5, rtol=0)
    # narrowing further must drop live channels: the answer changes
    narrower = ActiveEventNetPlusSeeded(max_disp=48, num_bins=2, refine_width=4)
    narrower.load_state_dict(narrow_refinement(wide.state_dict(), 4))
    with torch.no_grad():
        assert (narrower.eval()(left, right, seed)[0] - d_wide).abs().max() > 1e-3


def test_transfer_weights_narrows_a_wider_file(tmp_path):
    wide = _wide_network_with_dead_channels(width=8)
    save_weights(wide, tmp_path / "wide.safetensors")
    narrow = ActiveEventNetPlusSeeded(max_disp=48, num_bins=2, refine_width=6)
    assert transfer_weights(tmp_path / "wide.safetensors", narrow) == []  # every tensor transfers
    left, right, seed = _inputs()
    with torch.no_grad():
        torch.testing.assert_close(narrow.eval()(left, right, seed)[0], wide(left, right, seed)[0], atol=1e-4, rtol=0)
    # a narrower file cannot widen a network: its refinement is left out, the rest transfers
    wider = ActiveEventNetPlusSeeded(max_disp=48, num_bins=2, refine_width=10)
    left_out = transfer_weights(tmp_path / "wide.safetensors", wider)
    assert left_out and all(name.startswith("refine.") for name in left_out)


def test_narrow_refinement_checks_its_width():
    state = ActiveEventNetPlusSeeded(max_disp=48, num_bins=2, refine_width=8).state_dict()
    assert refinement_width(state) == 8
    same = narrow_refinement(state, 8)
    assert all(torch.equal(same[k], state[k]) for k in state)
    for bad in (0, 9, 6.0, True):
        with pytest.raises(ModelSettingsError, match="width"):
            narrow_refinement(state, bad)
    with pytest.raises(ModelSettingsError, match="refine.enc1.0.weight"):
        refinement_width({"features.0.weight": torch.zeros(1)})
