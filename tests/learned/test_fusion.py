"""Events + frames fusion: exact events-only fallback, the fusion formula, frames-only, errors."""

import numpy as np
import pytest
import torch

from hybridstereo import ShapeError
from hybridstereo.learned import ActiveEventNetPlus, ModelSettingsError
from hybridstereo.learned._fusion import (FRAME_MEAN, FRAME_STD, ActiveEventNetPlusFusion, CostFusion,
                                          frames_to_tensor)

from .conftest import randomise_batchnorm, small_pair

SMALL = dict(max_disp=48)


def fused_model(**kwargs):
    torch.manual_seed(0)
    return randomise_batchnorm(ActiveEventNetPlusFusion(**SMALL, **kwargs)).eval()


def frames(batch=2, seed=1):
    g = torch.Generator().manual_seed(seed)
    return torch.randn(batch, 1, 64, 128, generator=g), torch.randn(batch, 1, 64, 128, generator=g)


def events_only_twin(model):
    """ActiveEventNet+ holding exactly the fused model's event weights."""
    twin = ActiveEventNetPlus(**SMALL).eval()
    missing, unexpected = twin.load_state_dict(model.state_dict(), strict=False)
    assert not missing and all(k.startswith(("frame_", "fusion")) for k in unexpected)
    return twin


@torch.no_grad()
def test_missing_or_stale_frames_give_the_events_only_output_bit_for_bit():
    model = fused_model()
    twin = events_only_twin(model)
    left, right = small_pair(batch=2, bins=3)
    expected = twin(left, right)
    assert torch.equal(model(left, right), expected)
    fl, fr = frames()
    too_old = model.settings.max_frame_age_us + 1
    assert torch.equal(model(left, right, frames_left=fl, frames_right=fr, frame_age_us=[too_old] * 2), expected)
    mixed = model(left, right, frames_left=fl, frames_right=fr, frame_age_us=[0, too_old])
    assert torch.equal(mixed[1], expected[1])  # the stale sample keeps the events-only path
    assert not torch.allclose(mixed[0], expected[0])  # the fresh one is fused


@torch.no_grad()
def test_cost_fusion_formula_and_age_input():
    torch.manual_seed(0)
    fusion = randomise_batchnorm(CostFusion(4, age_scale_us=100_000.0)).eval()
    e, f = torch.randn(2, 4, 8, 8), torch.randn(2, 4, 8, 8)
    age = torch.tensor([0.0, 50_000.0])
    a = fusion.weights(e, f, age)
    assert torch.all((a > 0) & (a < 1))
    torch.testing.assert_close(fusion(e, f, age), e + a * (f - e))
    torch.testing.assert_close(fusion(e, e, age), e)  # frames that agree change nothing
    # the age is an input: the same volumes at another age give other weights
    a_old = fusion.weights(e, f, torch.tensor([0.0, 200_000.0]))
    torch.testing.assert_close(a_old[0], a[0])
    assert not torch.allclose(a_old[1], a[1])
    # an untrained fusion leans on the events (last bias −2)
    assert abs(CostFusion(4, age_scale_us=1.0).attend[-1].bias.mean().item() + 2.0) < 1e-6


def test_fused_training_step_reaches_the_frame_branch():
    model = ActiveEventNetPlusFusion(**SMALL).train()
    left, right = small_pair(batch=2, bins=2)
    fl, fr = frames()
    out = model(left, right, frames_left=fl, frames_right=fr, frame_age_us=[1000, 60_000], stages="all")
    assert len(out) == 4 and all(o.shape == (2, 64, 128) for o in out)
    sum(o.mean() for o in out).backward()
    for name in ("frame_features", "frame_refine", "fusion", "features"):
        grads = [p.grad for n, p in model.named_parameters() if n.startswith(name)]
        assert grads and any(g is not None and g.abs().sum() > 0 for g in grads), name


@torch.no_grad()
def test_frames_only_modality_runs_without_events():
    model = fused_model(modality="frames")
    fl, fr = frames()
    out = model(None, None, frames_left=fl, frames_right=fr)
    assert out.shape == (2, 64, 128) and torch.isfinite(out).all()
    assert 0 <= out.min() and out.max() <= 47
    with pytest.raises(ShapeError, match="needs frames_left"):
        model(None, None)


@torch.no_grad()
def test_events_modality_ignores_frames():
    model = fused_model(modality="events")
    left, right = small_pair(batch=2, bins=3)
    fl, fr = frames()
    assert torch.equal(model(left, right, frames_left=fl, frames_right=fr), model(left, right))


@pytest.mark.parametrize("kwargs, match", [
    (dict(frame_age_us=[-1, 0]), "negative age"),
    (dict(frame_age_us=[0]), "expected 2 ages"),
    (dict(frames_left=torch.zeros(2, 3, 64, 128)), "expected shape"),
    (dict(frames_left=torch.zeros(2, 1, 64, 128, dtype=torch.uint8)), "frames_to_tensor"),
])
@torch.no_grad()
def test_bad_frames_raise_shape_error(kwargs, match):
    model = fused_model()
    left, right = small_pair(batch=2, bins=3)
    fl, fr = frames()
    args = dict(frames_left=fl, frames_right=fr, frame_age_us=[0, 0])
    args.update(kwargs)
    with pytest.raises(ShapeError, match=match):
        model(left, right, **args)


def test_bad_settings_raise():
    with pytest.raises(ModelSettingsError, match="modality"):
        ActiveEventNetPlusFusion(**SMALL, modality="rgb")
    with pytest.raises(ModelSettingsError, match="age_scale_us"):
        ActiveEventNetPlusFusion(**SMALL, age_scale_us=0)


def test_frames_to_tensor_shapes_and_normalisation():
    grey = np.array([[0, 255]], np.uint8)
    x = frames_to_tensor(grey)
    assert x.shape == (1, 1, 1, 2)
    torch.testing.assert_close(x.flatten(), torch.tensor([-FRAME_MEAN / FRAME_STD, (1 - FRAME_MEAN) / FRAME_STD]))
    assert frames_to_tensor(np.zeros((4, 8, 8), np.uint8), channels=3).shape == (4, 3, 8, 8)
    assert frames_to_tensor(np.zeros((2, 8, 8, 3), np.uint8), channels=3).shape == (2, 3, 8, 8)
    with pytest.raises(ShapeError, match="uint8"):
        frames_to_tensor(np.zeros((8, 8), np.float32))
    with pytest.raises(ShapeError, match="3-channel frames"):
        frames_to_tensor(np.zeros((2, 8, 8, 3), np.uint8), channels=1)


def _stream_pair():
    from hybridstereo.synthetic import blinking_dot_pair

    return blinking_dot_pair(np.full((32, 64), 4.0, np.float32), duration_us=90_000, rng=2)[:2]


@torch.no_grad()
def test_predict_with_frames_picks_the_newest_frame_and_falls_back_without_one():
    from hybridstereo.learned import predict

    torch.manual_seed(3)
    net = randomise_batchnorm(ActiveEventNetPlusFusion(max_disp=48, num_bins=2)).eval()
    twin = ActiveEventNetPlus(max_disp=48, num_bins=2).eval()
    twin.load_state_dict(net.state_dict(), strict=False)
    left, right = _stream_pair()
    g = np.random.default_rng(0)
    fl, fr = g.integers(0, 256, (2, 3, 32, 64), dtype=np.uint8)
    frame_times = [10_000, 50_000, 85_000]
    labels = [40_000, 60_000, 80_000]
    kw = dict(model=net, times_us=labels, window_us=20_000)
    predict(left, right, **dict(kw, model=twin))  # warm-up: a process's first pass may take other oneDNN kernels
    events_only = predict(left, right, **dict(kw, model=twin))
    assert np.array_equal(predict(left, right, **kw), events_only)  # no frames: the events-only output
    fused = predict(left, right, frames_left=fl, frames_right=fr, frame_times_us=frame_times, **kw)
    assert fused.shape == (3, 32, 64) and not np.allclose(fused, events_only)
    # each label uses the newest frame at or before it (10 ms, 50 ms, 50 ms; the 85 ms frame is the future)
    for i, (label, frame) in enumerate(zip(labels, (0, 1, 1))):
        one = predict(left, right, frames_left=fl[frame], frames_right=fr[frame], frame_times_us=frame_times[frame],
                      **dict(kw, times_us=[label]))
        np.testing.assert_allclose(one[0], fused[i], atol=1e-5)
    # a label before every frame is computed from events alone
    early = predict(left, right, frames_left=fl[2:], frames_right=fr[2:], frame_times_us=[85_000], **kw)
    assert np.array_equal(early, events_only)


def test_predict_frame_errors():
    from hybridstereo.learned import ActiveEventNet, predict

    net = ActiveEventNetPlusFusion(max_disp=48, num_bins=2).eval()
    left, right = _stream_pair()
    frame = np.zeros((32, 64), np.uint8)
    kw = dict(model=net, times_us=[40_000], window_us=20_000)
    with pytest.raises(ShapeError, match="frame_times_us: required"):
        predict(left, right, frames_left=frame, frames_right=frame, **kw)
    with pytest.raises(ShapeError, match="give both"):
        predict(left, right, frames_left=frame, frame_times_us=0, **kw)
    with pytest.raises(ShapeError, match="sorted"):
        predict(left, right, frames_left=np.stack([frame] * 2), frames_right=np.stack([frame] * 2),
                frame_times_us=[5, 1], **kw)
    with pytest.raises(ShapeError, match=r"frames of \(16, 64\)"):
        predict(left, right, frames_left=frame[:16], frames_right=frame[:16], frame_times_us=0, **kw)
    with pytest.raises(ModelSettingsError, match="takes no frames"):
        predict(left, right, model=ActiveEventNet(max_disp=48).eval(), times_us=[40_000], window_us=20_000,
                frames_left=frame, frames_right=frame, frame_times_us=0)


def test_fusion_weights_round_trip(tmp_path):
    from hybridstereo.learned import load_weights, save_weights

    model = fused_model(modality="events+frames", frame_channels=3)
    path = save_weights(model, tmp_path / "fusion.safetensors")
    loaded = load_weights(path)
    assert type(loaded) is ActiveEventNetPlusFusion and loaded.settings == model.settings
    for (k, a), (_, b) in zip(model.state_dict().items(), loaded.state_dict().items()):
        assert torch.equal(a, b), k


@torch.no_grad()
def test_hints_guide_the_event_volumes_of_the_fused_model():
    model = fused_model()
    left, right = small_pair(batch=2, bins=3)
    fl, fr = frames()
    kw = dict(frames_left=fl, frames_right=fr, frame_age_us=[0, 0])
    hints = torch.full((2, 64, 128), float("nan"))
    hints[:, 20:40, 60:100] = 12.0
    assert torch.equal(model(left, right, hints=torch.full_like(hints, float("nan")), **kw), model(left, right, **kw))
    assert not torch.allclose(model(left, right, hints=hints, **kw), model(left, right, **kw))
