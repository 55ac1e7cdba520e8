"""The training recipe's parts: curriculum scenes, schedule, weight average, BatchNorm re-estimation,
step batches and augmentation, coarse intermediate stages."""

import math

import numpy as np
import pytest
import torch
from torch import nn

from hybridstereo.learned import ActiveEventNet, ModelSettingsError
from hybridstereo.learned._curriculum import CurriculumSettings, render_pair
from hybridstereo.learned._samples import StepBatches, augment_codes, right_view_disparity
from hybridstereo.learned._schedule import WeightAverage, learning_rate, recalibrate_batchnorm

CLEAN = CurriculumSettings(max_disp=48, miss_rate=(0.0, 0.0), noise_rate=(0.0, 0.0), camera_miss_rate=(0.0, 0.0),
                           hot_pixels=False)


def _agreement(left, right, disparity):
    """Fraction of left event pixels, not occluded in the right view, whose right twin (the pixel on
    either side of the sub-pixel match ``x − d``) has the same code."""
    visible = right_view_disparity(disparity)
    ys, xs = np.nonzero(left > 0)
    match = xs - disparity[ys, xs]
    lo, hi = np.floor(match).astype(int), np.ceil(match).astype(int)
    inside = (lo >= 0) & (hi < left.shape[1])
    ys, xs, lo, hi = ys[inside], xs[inside], lo[inside], hi[inside]
    seen = np.abs(visible[ys, np.rint(match[inside]).astype(int)] - disparity[ys, xs]) < 0.5
    code = left[ys, xs]
    same = (right[ys, lo] == code) | (right[ys, hi] == code)
    return float(np.mean(same[seen])), int(seen.sum())


def test_curriculum_scenes_match_at_their_disparity():
    for seed in range(4):
        left, right, disparity = render_pair(np.random.default_rng(seed), 64, 128, num_bins=2, settings=CLEAN)
        assert left.shape == right.shape == (2, 64, 128) and left.dtype == np.uint8
        assert disparity.shape == (64, 128) and disparity.dtype == np.float32
        assert CLEAN.min_disp <= disparity.min() and disparity.max() <= 0.85 * 48
        assert set(np.unique(left)) <= {0, 1, 2} and 0.03 < np.mean(left > 0) < 0.6
        agree, n = _agreement(left[0], right[0], disparity)
        assert n > 200 and agree > 0.9, (seed, agree)  # thin dots can fall between the right pixels
        # at a wrong shift the codes agree only by chance
        wrong, _ = _agreement(left[0], right[0], disparity + 3)
        assert wrong < 0.75 * agree, wrong


def test_curriculum_is_reproducible_and_varied():
    a = render_pair(np.random.default_rng([1, 2]), 32, 64)
    b = render_pair(np.random.default_rng([1, 2]), 32, 64)
    c = render_pair(np.random.default_rng([1, 3]), 32, 64)
    assert all(np.array_equal(x, y) for x, y in zip(a, b))
    assert not np.array_equal(a[2], c[2])
    with pytest.raises(ModelSettingsError, match="max_disp"):
        CurriculumSettings(max_disp=4)


def test_learning_rate_warms_up_then_decays_by_cosine():
    kw = dict(schedule="cosine", lr=1e-3, total_steps=1100, warmup_steps=100, final_lr_fraction=0.0)
    assert learning_rate(0, **kw) == pytest.approx(1e-5)
    assert learning_rate(99, **kw) == pytest.approx(1e-3)
    assert learning_rate(600, **kw) == pytest.approx(0.5e-3)
    assert learning_rate(1100, **kw) == pytest.approx(0.0, abs=1e-12)
    paper = dict(schedule="paper", lr=1e-3, total_steps=0, lr_milestones=(10, 12), lr_gamma=0.5)
    assert [learning_rate(0, epoch=e, **paper) for e in (0, 10, 12)] == [1e-3, 5e-4, 2.5e-4]


def test_weight_average_known_answer():
    model = nn.Linear(1, 1, bias=False)
    nn.init.constant_(model.weight, 0.0)
    average = WeightAverage(model, decay=0.5)
    with torch.no_grad():
        model.weight.fill_(1.0)
    average.update(model)  # d = min(0.5, 2/11)
    assert float(average.model.weight) == pytest.approx(1 - 2 / 11)
    state = average.state_dict()
    other = WeightAverage(model, decay=0.5)
    other.load_state_dict(state)
    assert other.updates == 1 and torch.equal(other.model.weight, average.model.weight)


def test_recalibrated_batchnorm_holds_the_plain_average():
    model = nn.Sequential(nn.Conv2d(1, 2, 1), nn.BatchNorm2d(2))
    gen = torch.Generator().manual_seed(0)
    batches = [torch.randn(3, 1, 4, 4, generator=gen) * (i + 1) + i for i in range(3)]
    recalibrate_batchnorm(model, batches, lambda m, b: m(b))
    with torch.no_grad():
        feats = [model[0](b) for b in batches]
    means = torch.stack([f.mean(dim=(0, 2, 3)) for f in feats])
    variances = torch.stack([f.var(dim=(0, 2, 3), unbiased=True) for f in feats])
    assert torch.allclose(model[1].running_mean, means.mean(0), atol=1e-5)
    assert torch.allclose(model[1].running_var, variances.mean(0), atol=1e-4)
    assert not model.training and model[1].momentum == 0.1


def test_cost_volume_batchnorm_takes_the_cumulative_average_too():
    net = ActiveEventNet(max_disp=48)
    gen = torch.Generator().manual_seed(1)
    batches = [tuple(torch.randn(2, 2, 3, 32, 64, generator=gen)) for _ in range(2)]
    recalibrate_batchnorm(net, batches, lambda m, b: m(*b))
    assert all(bn.num_batches_tracked == 2 for bn in net.modules() if isinstance(bn, nn.BatchNorm3d))


def test_right_view_disparity_keeps_the_nearest_surface():
    d = np.array([[2.0, 2.0, 4.0, 4.0, 1.0, np.nan]], dtype=np.float32)  # only x=4 lands inside (at 3)
    assert np.array_equal(right_view_disparity(d), np.array([[np.nan, np.nan, np.nan, 1.0, np.nan, np.nan]]),
                          equal_nan=True)
    d = np.array([[0.0, 0.0, 2.0, 0.0]], dtype=np.float32)  # x=0 (d 0) and x=2 (d 2) both land at 0
    assert np.array_equal(right_view_disparity(d), np.array([[2.0, 0.0, np.nan, 0.0]]), equal_nan=True)


def test_mirrored_pairs_still_match():
    left, right, disparity = render_pair(np.random.default_rng(5), 48, 96, num_bins=1, settings=CLEAN)
    clean, _ = _agreement(left[0], right[0], disparity)
    for seed in range(8):
        rng = np.random.default_rng(seed)
        new_left, new_right, new_gt = augment_codes(left, right, disparity, rng)
        assert new_left.shape == left.shape and new_gt.shape == disparity.shape
        # the codes stay matched at the new ground truth (up to the augmentation's own misses and noise)
        agree, n = _agreement(new_left[0], new_right[0], np.nan_to_num(new_gt, nan=1e3))
        wrong, _ = _agreement(new_left[0], new_right[0], np.nan_to_num(new_gt, nan=1e3) + 3)
        assert n > 100 and agree > 0.7 * clean and wrong < 0.75 * agree, (seed, agree, wrong)


def test_step_batches_are_a_pure_function_of_seed_and_step():
    kw = dict(batch_size=3, num_bins=2, seed=4, crop_at=lambda step: (32, 64), curriculum=1.0, augment=True,
              curriculum_settings=CurriculumSettings(max_disp=48), total_steps=10)
    a, b = StepBatches(None, **kw), StepBatches(None, **kw)
    first, again, other = a[3], b[3], a[4]
    assert first[0].shape == (3, 2, 3, 32, 64) and first[2].shape == (3, 32, 64)
    assert all(torch.equal(x, y) for x, y in zip(first[:3], again[:3]))
    assert not torch.equal(first[2], other[2])
    assert len(a) == 10 and first[3:5] == (0, (32, 64))
    with pytest.raises(ModelSettingsError, match="curriculum"):
        StepBatches(None, **{**kw, "curriculum": 0.5})


def test_coarse_stage_agrees_with_the_full_resolution_head_on_a_peaked_cost():
    net = ActiveEventNet(max_disp=48).eval()
    net.heads.classifiers[0] = nn.Identity()  # scores = cost
    for plane in (2, 5, 9):
        cost = torch.full((1, 12, 8, 16), -30.0)
        cost[:, plane] = 0.0
        with torch.no_grad():
            full = net.heads.stage(0, cost, (32, 64))[0]
            coarse = net.heads.coarse_stage(0, cost, (32, 64))
        assert float((full - coarse).abs().max()) < 1e-3, plane
        assert math.isclose(float(coarse.mean()), 4 * plane + 1.5, abs_tol=1e-3)


def test_curriculum_renders_a_given_disparity():
    plane = 6.0 + 0.05 * np.arange(64)[None, :].repeat(32, 0)
    left, right, d = render_pair(np.random.default_rng(0), 32, 64, settings=CLEAN, disparity=plane)
    assert np.allclose(d, plane, atol=1e-5)
    agree, n = _agreement(left[0], right[0], d)
    assert n > 50 and agree > 0.9
    with pytest.raises(ModelSettingsError, match="disparity"):
        render_pair(np.random.default_rng(0), 32, 64, disparity=plane[:, :10])


def test_matching_check_scores_a_network_that_answers_the_truth():
    from hybridstereo.learned import matching_check

    class Oracle(ActiveEventNet):
        """Answers 8 px everywhere: right at the 8 px shift, 4 px off at 4 and 12."""

        def disparity_and_confidence(self, left, right, **kwargs):  # what predict runs
            answer = torch.full((left.shape[0], *left.shape[-2:]), 8.0)
            return answer, torch.ones_like(answer)

    rows = matching_check(Oracle(max_disp=48).eval(), height=32, width=64, shifts=(4, 8, 12), planes=())
    assert [r["case"] for r in rows] == ["shift 4 px", "shift 8 px", "shift 12 px"]
    assert [round(r["median_error"], 4) for r in rows] == [4.0, 0.0, 4.0]
    assert all(r["moved"] == 0.0 for r in rows)  # it ignores the right view


def test_identity_init_makes_hourglasses_and_refinement_identities():
    from hybridstereo.learned._aggregation import CostRefinement, Hourglass
    from hybridstereo.learned._init import identity_init

    torch.manual_seed(0)
    x = torch.rand(2, 12, 16, 32)  # a cost volume is non-negative (its last layer is a ReLU)
    hourglass, refine = identity_init(Hourglass(12)), identity_init(CostRefinement(12))
    for mode in (True, False):
        hourglass.train(mode), refine.train(mode)
        with torch.no_grad():
            torch.testing.assert_close(hourglass(x), x)
            torch.testing.assert_close(refine(x), 2 * x)
    assert not torch.allclose(Hourglass(12).eval()(x), x)  # the default initialisation is no identity


def test_untrained_identity_network_is_winner_take_all_on_its_cost_volume():
    from hybridstereo.learned._init import identity_init

    torch.manual_seed(1)
    net = identity_init(ActiveEventNet(max_disp=48)).eval()
    with torch.no_grad():  # fresh running statistics can leave the eval-mode volume all 0 (ReLU): make it answer
        net.cost_volume.volume11[0].weight.abs_()
    left, right, _ = render_pair(np.random.default_rng(3), 32, 128, settings=CLEAN)
    from hybridstereo.learned._data import decode_paper_codes

    l, r = decode_paper_codes(left), decode_paper_codes(right)
    with torch.no_grad():
        out = net(l, r)
        volume = net.cost_volume(net.features(l), net.features(r))
        scale = (1 + net.heads.classifiers[3][1].eps) ** -0.5  # the head's BatchNorm at its initial statistics
        wta = net.heads.stage(3, 2 * scale * volume, (32, 128))[0]
    assert volume.abs().max() > 0
    torch.testing.assert_close(out, wta, atol=1e-3, rtol=0)


def test_train_settings_init():
    from hybridstereo.learned._init import identity_init
    from hybridstereo.learned._train import TrainSettings

    settings = TrainSettings(max_disp=48)
    assert settings.init == "identity" and TrainSettings.paper_recipe(max_disp=48).init == "default"
    built = settings.build_model()
    reference = identity_init(TrainSettings(max_disp=48, init="default").build_model())
    for (name, a), b in zip(built.state_dict().items(), reference.state_dict().values()):
        assert torch.equal(a, b), name
    old = settings.to_json().replace(', "init": "identity"', "")
    assert TrainSettings.from_json(old).init == "default"  # a run saved before identity init
    with pytest.raises(ModelSettingsError, match="init must be one of"):
        TrainSettings(max_disp=48, init="zeros")


def test_activeeventnet_plus_with_temporal_skip_starts_as_the_activeeventnet_it_is_fine_tuned_from():
    from hybridstereo.learned import ActiveEventNetPlus
    from hybridstereo.learned._train import TrainSettings

    torch.manual_seed(0)
    single = TrainSettings(model="activeeventnet", max_disp=48).build_model()
    for p in single.parameters():  # trained-looking weights, not the identity start
        p.data.add_(0.05 * torch.randn_like(p))
    single.eval()
    plus = TrainSettings(model="activeeventnet_plus", max_disp=48, num_bins=3).build_model()
    left_out = plus.load_state_dict(single.state_dict(), strict=False)
    assert sorted(left_out.missing_keys) == sorted(k for k in plus.state_dict() if k.startswith("temporal."))
    plus.eval()
    left, right = torch.rand(2, 3, 3, 64, 192), torch.rand(2, 3, 3, 64, 192)
    with torch.no_grad():
        expected = single(left[:, -1], right[:, -1])
        torch.testing.assert_close(plus(left, right), expected, atol=1e-3, rtol=0)
        # the skip is the only path from the reference bin: the paper's form answers differently
        paper = ActiveEventNetPlus(max_disp=48, num_bins=3).eval()
        paper.load_state_dict(plus.state_dict())
        assert (paper(left, right) - expected).abs().max() > 0.1
        # the fusion passes the reference bin through, and the earlier bins reach it once the projection moves
        sequence = torch.rand(2, 3, 12, 16, 48)
        torch.testing.assert_close(plus.temporal(sequence, 2), sequence[:, 2])
        plus.temporal.project.weight.data.normal_(0, 0.5)
        changed = sequence.clone()
        changed[:, 0] = torch.rand_like(changed[:, 0])
        assert (plus.temporal(changed, 2) - plus.temporal(sequence, 2)).abs().max() > 1e-2
    saved = TrainSettings(model="activeeventnet_plus", max_disp=48).to_json()
    assert TrainSettings.from_json(saved.replace(', "temporal_residual": true', "")).temporal_residual is False
    assert ActiveEventNetPlus(max_disp=48).settings.temporal_residual is False  # old weight files: the paper's form
    # a single-bin run saved before the skip existed resumes: the setting does not apply to it
    from hybridstereo.learned._train import _same_run

    single_saved = TrainSettings(model="activeeventnet", max_disp=48).to_json().replace(', "temporal_residual": true', "")
    assert _same_run(TrainSettings.from_json(single_saved), TrainSettings(model="activeeventnet", max_disp=48))
    assert not _same_run(TrainSettings.from_json(saved.replace(', "temporal_residual": true', "")),
                         TrainSettings(model="activeeventnet_plus", max_disp=48))
    with pytest.raises(ModelSettingsError, match="temporal_residual must be a bool"):
        ActiveEventNetPlus(max_disp=48, temporal_residual=1)
