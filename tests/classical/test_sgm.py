"""OpenCV StereoSGBM adapter: conventions, modes, confidence, known answers."""

import numpy as np
import pytest

import hybridstereo
from hybridstereo import ShapeError
from hybridstereo.classical import ClassicalError, SGBMSettings, from_opencv_disparity, sgm


def test_opencv_fixed_point_conversion():
    raw = np.array([[-16, 0, 16, 40, 1024]], np.int16)
    d = from_opencv_disparity(raw, 64)
    assert d.dtype == np.float32
    np.testing.assert_array_equal(d, np.array([[np.nan, 0.0, 1.0, 2.5, np.nan]], np.float32))


@pytest.mark.parametrize("mode", ["sgbm", "3way", "hh", "hh4"])
def test_modes_recover_a_shift(rng, mode):
    left = (rng.random((50, 100)) * 255).astype(np.uint8)
    right = np.roll(left, -9, axis=1)
    d = sgm(left, right, max_disp=32, mode=mode)
    assert d.shape == left.shape and d.dtype == np.float32
    inner = d[5:-5, 40:95]
    assert np.isfinite(inner).mean() > 0.9
    assert np.abs(inner[np.isfinite(inner)] - 9).max() < 0.5


def test_slanted_plane_epe_below_half_pixel(slanted_pair):
    left, right, _ = slanted_pair
    truth = hybridstereo.synthetic.slanted_plane_disparity()
    d = hybridstereo.sgm(left, right, times_us=50_000, window_us=50_000, max_disp=64, mode="sgbm")
    assert d.shape == (260, 346)
    ok = np.isfinite(d)
    assert ok.mean() > 0.6
    assert np.abs(d[ok] - truth[ok]).mean() < 0.5


def test_confidence_and_batch(rng):
    left = (rng.random((2, 40, 90)) * 200).astype(np.float32)
    right = np.roll(left, -5, axis=2)
    right[1] = rng.random((40, 90)) * 200  # second pair: no correspondence at all
    before = left.copy()
    d, c = sgm(left[:, None], right[:, None], max_disp=16, return_confidence=True)  # a batch is [N, 1, H, W]
    np.testing.assert_array_equal(left, before)
    assert d.shape == c.shape == (2, 40, 90)
    assert ((c >= 0) & (c <= 1)).all() and (c[np.isnan(d)] == 0).all()
    good = np.isfinite(d[0])
    assert np.median(c[0][good]) > 0.9
    answered_noise = np.isfinite(d[1])
    assert not answered_noise.any() or np.median(c[1][answered_noise]) < np.median(c[0][good])


def test_max_disp_not_multiple_of_16(rng):
    left = (rng.random((30, 80)) * 255).astype(np.uint8)
    d = sgm(left, np.roll(left, -3, axis=1), max_disp=20)
    assert np.nanmax(d) < 20
    assert SGBMSettings(max_disp=20).num_disparities == 32


@pytest.mark.parametrize("kwargs", [dict(mode="fast"), dict(block_size=4), dict(P1=100, P2=50), dict(uniqueness=101),
                                    dict(max_disp=0)])
def test_bad_settings(kwargs):
    with pytest.raises(ClassicalError):
        sgm(np.zeros((20, 40), np.uint8), np.zeros((20, 40), np.uint8), **kwargs)


def test_bad_arrays():
    with pytest.raises(ShapeError, match="right_bins"):
        sgm(np.zeros((20, 40), np.uint8), np.zeros((2, 20, 40), np.uint8))
    with pytest.raises(ShapeError, match="numeric"):
        sgm(np.zeros((20, 40), dtype=object), np.zeros((20, 40), np.uint8))
    with pytest.raises(hybridstereo.EventFormatError, match="times_us"):
        left, right, _ = hybridstereo.synthetic.blinking_dot_pair(np.full((20, 40), 3.0), duration_us=10_000, rng=0)
        sgm(left, right)
