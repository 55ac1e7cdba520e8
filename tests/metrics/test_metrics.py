"""Disparity and depth metrics against hand-computed values (DESIGN §7)."""

import math

import numpy as np
import pytest

from hybridstereo import ShapeError
from hybridstereo.metrics import METRIC_KEYS, evaluate, evaluate_depth

NAN = np.nan

# gt: 0 and NaN invalid, 200 ≥ max_disp excluded; pred NaN unanswered.
GT = np.array([[10.0, 20.0, 0.0, NAN], [100.0, 200.0, 50.0, 5.0]])
PRED = np.array([[11.0, 24.0, 3.0, 3.0], [104.0, 190.0, NAN, 5.5]])
# answered: (10→11, e=1), (20→24, e=4), (100→104, e=4), (5→5.5, e=0.5); valid gt: 10, 20, 100, 50, 5


def test_hand_computed_single_frame():
    r = evaluate(PRED, GT)
    assert set(METRIC_KEYS) <= set(r)
    assert r["epe"] == pytest.approx((1 + 4 + 4 + 0.5) / 4)
    assert r["rmse"] == pytest.approx(math.sqrt((1 + 16 + 16 + 0.25) / 4))
    # D1: |e| > 3 AND |e| > 5 % gt — gt 20 (4 > 1) yes; gt 100 (4 > 5?) no
    assert r["d1"] == pytest.approx(1 / 4)
    assert r["bad1"] == pytest.approx(2 / 4)  # |e| = 1 is not > 1
    assert r["bad2"] == pytest.approx(2 / 4)
    assert r["bad3"] == pytest.approx(2 / 4)
    assert r["density"] == pytest.approx(4 / 5)
    assert (r["n_valid"], r["n_gt"]) == (4, 5)


def test_d1_and_rule_both_ways():
    gt = np.array([[100.0, 100.0, 40.0, 40.0]])
    pred = np.array([[104.0, 106.0, 42.5, 43.5]])
    # e = 4 (>3, not >5), 6 (>3, >5), 2.5 (not >3, >2), 3.5 (>3, >2)
    r = evaluate(pred, gt)
    assert r["d1"] == pytest.approx(2 / 4)
    assert r["bad3"] == pytest.approx(3 / 4)


def test_max_disp_bound_and_zero_gt():
    gt = np.array([[0.0, 191.9, 192.0, 250.0]])
    pred = np.array([[50.0, 191.9, 0.0, 0.0]])
    r = evaluate(pred, gt)
    assert r["n_gt"] == 1 and r["epe"] == pytest.approx(0.0)
    r = evaluate(pred, gt, max_disp=300)
    assert r["n_gt"] == 3 and r["epe"] == pytest.approx((0 + 192 + 250) / 3)


def test_empty_sets_give_nan_and_zero_density():
    gt = np.zeros((3, 4))
    r = evaluate(np.ones((3, 4)), gt)
    assert all(math.isnan(r[k]) for k in ("epe", "rmse", "d1", "bad1", "bad2", "bad3"))
    assert r["density"] == 0.0 and r["n_valid"] == 0
    r = evaluate(np.full((3, 4), NAN), np.full((3, 4), 5.0))  # valid gt, nothing answered
    assert math.isnan(r["epe"]) and r["density"] == 0.0 and r["n_gt"] == 12


def test_frames_average_over_answered_frames():
    gt = np.stack([np.full((2, 2), 10.0), np.full((2, 2), 10.0), np.zeros((2, 2))])
    pred = np.stack([np.full((2, 2), 11.0), np.array([[14.0, NAN], [NAN, NAN]]), np.ones((2, 2))])
    r = evaluate(pred, gt)
    # frame 0: epe 1, density 1; frame 1: epe 4, density 0.25; frame 2: no valid gt
    assert r["epe"] == pytest.approx((1 + 4) / 2)
    assert r["bad3"] == pytest.approx((0 + 1) / 2)
    assert r["density"] == pytest.approx((1 + 0.25) / 2)
    assert r["n_frames"] == 2 and r["n_valid"] == 5 and r["n_gt"] == 8
    pooled = evaluate(pred, gt, aggregate="pixels")
    assert pooled["epe"] == pytest.approx((4 * 1 + 4) / 5)
    assert pooled["density"] == pytest.approx(5 / 8)
    frames = evaluate(pred, gt, per_frame=True)
    assert len(frames) == 3 and frames[1]["epe"] == 4.0 and math.isnan(frames[2]["epe"])
    assert frames[2]["density"] == 0.0


def test_frame_with_gt_but_no_answer_counts_in_density_only():
    gt = np.full((2, 1, 2), 10.0)
    pred = np.stack([np.full((1, 2), 10.0), np.full((1, 2), NAN)])
    r = evaluate(pred, gt)
    assert r["epe"] == 0.0 and r["n_frames"] == 1 and r["density"] == pytest.approx(0.5)


def test_mask_selects_pixels():
    mask = np.array([[True, False, True, True], [False, True, True, True]])
    r = evaluate(PRED, GT, mask=mask)
    # drops gt 20 (e=4) and gt 100 (e=4): answered (10, e=1), (5, e=0.5); valid 10, 50, 5
    assert r["epe"] == pytest.approx(0.75) and r["density"] == pytest.approx(2 / 3)
    both = evaluate(np.stack([PRED, PRED]), np.stack([GT, GT]), mask=mask)  # (H, W) mask broadcast
    assert both["epe"] == pytest.approx(0.75)
    with pytest.raises(ShapeError, match="bool"):
        evaluate(PRED, GT, mask=mask.astype(int))
    with pytest.raises(ShapeError, match="mask has shape"):
        evaluate(PRED, GT, mask=np.ones((3, 3), bool))


def test_inputs_untouched_and_int_gt_accepted():
    pred, gt = PRED.copy(), GT.copy()
    evaluate(pred, gt)
    np.testing.assert_array_equal(pred, PRED)
    np.testing.assert_array_equal(gt, GT)
    r = evaluate(np.array([[3.0, 4.0]], np.float32), np.array([[3, 0]], np.uint16))
    assert r["epe"] == 0.0 and r["n_gt"] == 1


def test_shape_errors():
    with pytest.raises(ShapeError, match="must match"):
        evaluate(np.zeros((2, 3)), np.zeros((3, 2)))
    with pytest.raises(ShapeError, match=r"\[H, W\] or \[N, H, W\]"):
        evaluate(np.zeros(3), np.zeros(3))
    with pytest.raises(ShapeError, match="aggregate"):
        evaluate(PRED, GT, aggregate="mean")
    with pytest.raises(ShapeError, match="max_disp"):
        evaluate(PRED, GT, max_disp=0)


def test_depth_errors_hand_computed():
    f, b = 100.0, 0.1  # Z = 10 / d
    gt = np.array([[10.0, 20.0, 5.0, 2.0, 0.0]])  # Z = 1, 0.5, 2, 5, invalid
    pred = np.array([[8.0, 20.0, 4.0, -1.0, 3.0]])  # Z = 1.25, 0.5, 2.5, (d ≤ 0: no depth)
    r = evaluate_depth(pred, gt, focal_px=f, baseline_m=b, ranges_m=((0.0, 1.0), (1.0, 3.0), (3.0, np.inf)))
    assert r["n_valid"] == 3 and r["density"] == pytest.approx(3 / 4)
    assert r["abs_rel"] == pytest.approx((0.25 + 0 + 0.25) / 3)
    assert r["rmse_m"] == pytest.approx(math.sqrt((0.0625 + 0 + 0.25) / 3))
    assert r["mae_m"] == pytest.approx((0.25 + 0 + 0.5) / 3)
    assert r["sq_rel"] == pytest.approx((0.0625 / 1 + 0 + 0.25 / 2) / 3)
    near, mid, far = r["by_range"]
    assert near["range_m"] == (0.0, 1.0) and near["n_valid"] == 1 and near["abs_rel"] == 0.0
    assert mid["n_valid"] == 2 and mid["rmse_m"] == pytest.approx(math.sqrt((0.0625 + 0.25) / 2))
    assert far["n_valid"] == 0 and math.isnan(far["abs_rel"])
    with pytest.raises(ShapeError, match="lo < hi"):
        evaluate_depth(pred, gt, focal_px=f, baseline_m=b, ranges_m=((2.0, 1.0),))
    with pytest.raises(ValueError, match="baseline_m"):
        evaluate_depth(pred, gt, focal_px=f, baseline_m=0.0)


def test_synthetic_pair_perfect_prediction(slanted_pair):
    _, _, gt = slanted_pair
    r = evaluate(gt, gt)
    assert r["epe"] == 0.0 and r["d1"] == 0.0 and r["density"] == 1.0
    shifted = evaluate(gt + np.float32(1.5), gt)
    assert shifted["epe"] == pytest.approx(1.5, abs=1e-5) and shifted["bad1"] == 1.0 and shifted["bad2"] == 0.0
