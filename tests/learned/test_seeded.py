"""The classical-seeded network: known answers of its parts, its zero-residual start, and that it learns."""

import numpy as np
import pytest
import torch
from scipy import ndimage

from hybridstereo import ShapeError
from hybridstereo.learned import ActiveEventNetPlusSeeded, ActiveEventNetPlusSeededSettings, ModelSettingsError
from hybridstereo.learned._curriculum import CurriculumSettings, render_pair
from hybridstereo.learned._data import decode_paper_codes
from hybridstereo.learned._seeded import band_correlation, fill_seed
from hybridstereo.metrics import fill_nearest

H, W = 64, 128


def _seeds(batch=2, seed=0):
    rng = np.random.default_rng(seed)
    values = np.full((batch, H, W), np.nan, np.float32)
    for b in range(batch):
        ys, xs = rng.integers(0, H, 60), rng.integers(0, W, 60)
        values[b, ys, xs] = rng.uniform(1, 40, 60)
    return torch.from_numpy(values)


def test_fill_seed_is_nearest_fill_with_its_distance():
    seed = _seeds()
    filled, distance = fill_seed(seed)
    for b in range(2):
        np.testing.assert_array_equal(filled[b].numpy(), fill_nearest(seed[b].numpy()))
        np.testing.assert_allclose(distance[b].numpy(), ndimage.distance_transform_edt(~np.isfinite(seed[b].numpy())),
                                   rtol=1e-6)
    empty, far = fill_seed(torch.full((1, 8, 8), float("nan")))
    assert torch.isnan(empty).all() and torch.isinf(far).all()


def test_band_correlation_peaks_at_the_true_disparity():
    torch.manual_seed(0)
    left = torch.randn(1, 8, 16, 40)
    shift_q = 3  # 1/4-resolution columns, i.e. a disparity of 12 px
    right = torch.zeros_like(left)
    right[..., :-shift_q] = left[..., shift_q:]  # right(x − 3) = left(x)
    offsets = torch.arange(-4, 5, dtype=torch.float32)  # px
    centre = torch.full((1, 1, 16, 40), 10.0)  # the true disparity is centre + 2 px
    band = band_correlation(left, right, centre, offsets, groups=2).reshape(1, 2, 9, 16, 40).mean(1)
    inner = band[..., 8:]
    assert (inner.argmax(dim=1) == 6).float().mean() > 0.95  # offset +2 px
    torch.testing.assert_close(inner[:, 6], (left ** 2).mean(1)[..., 8:])


def _band_by_grid_sampling(left, right, centre, offsets, groups):
    """The band by bilinear grid sampling of every channel at every offset (the first implementation)."""
    n, c, h, w = left.shape
    k = len(offsets)
    xs = torch.arange(w, dtype=left.dtype).reshape(1, 1, 1, w)
    ys = torch.arange(h, dtype=left.dtype).reshape(1, 1, h, 1).expand(n, k, h, w)
    x_right = xs - (centre + offsets.reshape(1, -1, 1, 1)) / 4
    grid = torch.stack((2 * x_right / (w - 1) - 1, 2 * ys / (h - 1) - 1), dim=-1)
    sampled = torch.nn.functional.grid_sample(right, grid.reshape(n, k * h, w, 2), mode="bilinear",
                                              padding_mode="zeros", align_corners=True).reshape(n, c, k, h, w)
    lg = left.reshape(n, groups, c // groups, 1, h, w)
    return (lg * sampled.reshape(n, groups, c // groups, k, h, w)).mean(dim=2).reshape(n, groups * k, h, w)


@pytest.mark.parametrize("offsets", [torch.arange(-4, 5, dtype=torch.float32), torch.tensor([-2.5, 0.0, 3.0, 7.0])])
def test_band_correlation_equals_grid_sampling(offsets):
    # fractional centres, some pixels reading left of the view's first column and right of its last
    torch.manual_seed(3)
    left, right = torch.randn(2, 16, 12, 30), torch.randn(2, 16, 12, 30)
    centre = torch.rand(2, 1, 12, 30) * 60 - 10
    torch.testing.assert_close(band_correlation(left, right, centre, offsets, groups=4),
                               _band_by_grid_sampling(left, right, centre, offsets, groups=4), atol=1e-5, rtol=1e-4)


@pytest.mark.parametrize("refine_width", [32, 16])
def test_untrained_network_returns_the_filled_seed(refine_width, tmp_path):
    from hybridstereo.learned import load_weights, save_weights

    torch.manual_seed(1)
    net = ActiveEventNetPlusSeeded(max_disp=48, refine_width=refine_width)
    assert net.refine.enc1[0].out_channels == refine_width
    save_weights(net, tmp_path / "w.safetensors")  # the width travels with the weights
    assert load_weights(tmp_path / "w.safetensors").settings.refine_width == refine_width
    left, right = torch.randn(2, 3, 3, H, W), torch.randn(2, 3, 3, H, W)
    seed = _seeds()
    filled, _ = fill_seed(seed)
    for mode in (True, False):
        net.train(mode)
        with torch.no_grad():
            disparity, confidence = net(left, right, seed, torch.rand(2, H, W))
        torch.testing.assert_close(disparity, filled, rtol=0, atol=0)
        assert ((confidence > 0) & (confidence < 1)).all()
    with torch.no_grad():  # no seed at all: the coarse full-range estimate, finite everywhere
        disparity, _, coarse, _ = net(left, right, torch.full((2, H, W), float("nan")), stages="train")
    torch.testing.assert_close(disparity, coarse)
    assert torch.isfinite(disparity).all() and 0 <= disparity.min() and disparity.max() <= 48


def test_seeded_network_learns_to_beat_a_noisy_seed():
    rng = np.random.default_rng(4)
    settings = CurriculumSettings(max_disp=48, noise_rate=(0.0, 0.0), hot_pixels=False)
    samples = [render_pair(rng, H, W, num_bins=2, settings=settings) for _ in range(2)]
    left = torch.stack([decode_paper_codes(s[0]) for s in samples])
    right = torch.stack([decode_paper_codes(s[1]) for s in samples])
    gt = torch.from_numpy(np.stack([s[2] for s in samples]))
    seed = gt + torch.from_numpy(rng.normal(0, 1.5, gt.shape).astype(np.float32))
    seed[torch.from_numpy(rng.random(gt.shape) < 0.8)] = float("nan")
    torch.manual_seed(0)
    net = ActiveEventNetPlusSeeded(max_disp=48, num_bins=2)
    optimizer = torch.optim.Adam(net.parameters(), lr=2e-3)
    start = float((fill_seed(seed)[0] - gt).abs().mean())
    smooth_l1 = torch.nn.functional.smooth_l1_loss
    for _ in range(80):
        disparity, _, coarse, band = net(left, right, seed, stages="train")
        loss = smooth_l1(disparity, gt) + 0.2 * smooth_l1(coarse, gt) + 0.5 * smooth_l1(band, gt)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    net.eval()
    with torch.no_grad():
        end = float((net(left, right, seed)[0] - gt).abs().mean())
    assert end < 0.6 * start, (start, end)  # measured: 1.91 → 0.84 px in 80 steps (the 1/4-resolution refinement: 1.64)


def test_seeded_network_rejects_bad_input():
    net = ActiveEventNetPlusSeeded(max_disp=48)
    pair = torch.zeros(1, 3, 3, H, W)
    with pytest.raises(ShapeError, match="seed"):
        net(pair, pair, torch.zeros(1, H, W - 1))
    with pytest.raises(ShapeError, match="left"):
        net(pair[:, 0], pair[:, 0], torch.zeros(1, H, W))
    with pytest.raises(ShapeError, match="multiples of 16"):
        net(pair[..., :60, :], pair[..., :60, :], torch.zeros(1, 60, W))
    with pytest.raises(ModelSettingsError, match="stages"):
        net(pair, pair, torch.zeros(1, H, W), stages="all")
    with pytest.raises(ModelSettingsError, match="groups"):
        ActiveEventNetPlusSeededSettings(groups=5)
    with pytest.raises(ModelSettingsError, match="band_px"):
        ActiveEventNetPlusSeededSettings(band_px=0)


def test_simulated_seeds_look_like_a_classical_answer():
    from hybridstereo.learned._seeds import SeedSettings, simulate_seed

    rng = np.random.default_rng(0)
    left, _, gt = render_pair(rng, H, W, settings=CurriculumSettings(max_disp=48))
    clean = SeedSettings(reach_px=(0, 0), answered=(1.0, 1.0), noise_px=(0.1, 0.1), outliers=(0.0, 0.0),
                         fattening_px=(0, 0))
    seed, confidence = simulate_seed(gt, left, np.random.default_rng(1), max_disp=48, settings=clean)
    answered = np.isfinite(seed)
    np.testing.assert_array_equal(answered, left[-1] > 0)  # answers exactly at the events
    assert abs(np.std(seed[answered] - gt[answered]) - 0.1) < 0.02
    assert np.isfinite(confidence[answered]).all() and np.isnan(confidence[~answered]).all()
    assert ((0 <= confidence[answered]) & (confidence[answered] <= 1)).all()
    noisy = SeedSettings(reach_px=(2, 2), answered=(0.5, 0.5), outliers=(0.2, 0.2), noise_px=(0.1, 0.1))
    seed, confidence = simulate_seed(gt, left, np.random.default_rng(2), max_disp=48, settings=noisy)
    answered = np.isfinite(seed)
    assert answered.sum() > (left[-1] > 0).sum()  # the window reaches past the events
    wrong = np.abs(seed - gt)[answered] > 3
    assert 0.1 < wrong.mean() < 0.35
    # confidence is informative: higher on good answers than on gross errors
    assert confidence[answered][~wrong].mean() > confidence[answered][wrong].mean() + 0.2


def test_predict_runs_the_seeded_network_on_census_pattern_it_computes_itself():
    from hybridstereo.learned import classical_hints, predict
    from hybridstereo.synthetic import blinking_dot_pair, slanted_plane_disparity

    disp = slanted_plane_disparity(64, 160, d0=8.0, dx=0.02, dy=0.0)
    left, right, _ = blinking_dot_pair(disp, duration_us=600_000, f_mod_hz=60.0, dot_density=0.05, rng=2)
    times = [550_000, 600_000]
    torch.manual_seed(0)
    net = ActiveEventNetPlusSeeded(max_disp=32, num_bins=2).eval()
    out, confidence = predict(left, right, model=net, times_us=times, window_us=50_000, return_confidence=True)
    hints, _ = classical_hints(left, right, times, 50_000, method="census_pattern", max_disp=32)
    assert out.shape == confidence.shape == (2, 64, 160)
    assert np.isfinite(hints).mean() > 0.05
    # untrained: the filled census_pattern seed, exactly
    np.testing.assert_array_equal(out, fill_seed(torch.from_numpy(hints))[0].numpy())
    # given hints are the seed
    given = np.where(np.isfinite(hints), 12.0, np.nan).astype(np.float32)
    np.testing.assert_array_equal(predict(left, right, model=net, times_us=times, window_us=50_000, hints=given),
                                  np.full_like(out, 12.0))
    # a known projector frequency is passed on to census_pattern
    wrong, _ = classical_hints(left, right, times, 50_000, method="census_pattern", max_disp=32, f_mod=47.0)
    assert not np.array_equal(wrong, hints, equal_nan=True)  # a frequency the projector does not have
    np.testing.assert_array_equal(predict(left, right, model=net, times_us=times, window_us=50_000, f_mod=47.0),
                                  fill_seed(torch.from_numpy(wrong))[0].numpy())
    with pytest.raises(ModelSettingsError, match="f_mod"):
        predict(left, right, model="activeeventnet", times_us=times, window_us=50_000, f_mod=60.0)
    # labels one bin apart stream (one features pass per new bin): the same maps as one call per label
    for p in net.refine.parameters():
        p.data.add_(0.05 * torch.randn_like(p))
    spaced = [500_000, 550_000, 600_000]
    together = predict(left, right, model=net, times_us=spaced, window_us=50_000, f_mod=60.0)
    for k, t in enumerate(spaced):
        alone = predict(left, right, model=net, times_us=t, window_us=50_000, f_mod=60.0)
        np.testing.assert_allclose(together[k], alone, atol=1e-4)
    first_seed, _ = classical_hints(left, right, [500_000], 50_000, method="census_pattern", max_disp=32, f_mod=60.0)
    filled_first = fill_seed(torch.from_numpy(first_seed))[0][0].numpy()
    assert np.abs(together[0] - filled_first).mean() > 0.01  # refined: not a comparison of two filled seeds
    with pytest.raises(ShapeError, match="needs its seed"):
        predict(torch.zeros(1, 2, 3, 64, 160), torch.zeros(1, 2, 3, 64, 160), model=net)
    with pytest.raises(ModelSettingsError, match="not as guidance"):
        from hybridstereo.learned import GuidanceSettings

        predict(left, right, model=net, times_us=times, window_us=50_000, guidance=GuidanceSettings())
