"""Disparity ↔ depth: Z = f·B/d with explicit units, invalid as NaN."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hybridstereo.geometry import CalibrationError, StereoCalibration, depth_to_disparity, disparity_to_depth


def test_known_values_and_invalid():
    d = np.array([[10.0, 0.0, -3.0], [np.nan, np.inf, 340.0 * 0.059]], dtype=np.float32)
    z = disparity_to_depth(d, focal_px=340.0, baseline_m=0.059)
    assert z.dtype == np.float32 and z.shape == d.shape
    assert z[0, 0] == pytest.approx(340 * 0.059 / 10)
    assert np.isnan(z[0, 1]) and np.isnan(z[0, 2]) and np.isnan(z[1, 0]) and np.isnan(z[1, 1])
    assert z[1, 2] == pytest.approx(1.0)
    back = depth_to_disparity(np.array([2.006, 0.0, np.nan]), focal_px=340.0, baseline_m=0.059)
    assert back[0] == pytest.approx(10.0) and np.isnan(back[1:]).all()


def test_input_untouched_and_scalar():
    d = np.array([5.0, 0.0])
    disparity_to_depth(d, focal_px=100.0, baseline_m=0.1)
    np.testing.assert_array_equal(d, [5.0, 0.0])
    assert float(disparity_to_depth(2.0, focal_px=100.0, baseline_m=0.1)) == pytest.approx(5.0)


@pytest.mark.parametrize("kw", [{"focal_px": 0.0, "baseline_m": 0.1}, {"focal_px": 100.0, "baseline_m": -1.0},
                                {"focal_px": np.nan, "baseline_m": 0.1}])
def test_bad_rig(kw):
    with pytest.raises(CalibrationError, match="positive finite"):
        disparity_to_depth(np.ones(2), **kw)


def test_agrees_with_calibration_q():
    c = StereoCalibration.ideal()
    disp = np.full((260, 346), 12.5, dtype=np.float32)
    z = disparity_to_depth(disp, focal_px=c.focal_px, baseline_m=c.baseline_m)
    np.testing.assert_allclose(c.reproject(disp)[..., 2], z, rtol=1e-6)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(0.01, 500.0), min_size=1, max_size=20), st.floats(50.0, 2000.0), st.floats(0.01, 1.0))
def test_round_trip(values, focal_px, baseline_m):
    d = np.array(values)
    back = depth_to_disparity(disparity_to_depth(d, focal_px=focal_px, baseline_m=baseline_m),
                              focal_px=focal_px, baseline_m=baseline_m)
    np.testing.assert_allclose(back, d, rtol=1e-6)
