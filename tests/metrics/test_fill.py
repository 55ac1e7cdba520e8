"""The fair protocol's fillers and floor: known answers."""

import numpy as np
import pytest

from hybridstereo import ShapeError
from hybridstereo.metrics import fill_background, fill_nearest, oracle_constant

NAN = np.nan


def test_nearest_fill_takes_the_closest_answer_in_2d():
    d = np.array([[NAN, 5.0, NAN, NAN, 2.0, NAN],
                  [NAN, NAN, NAN, NAN, NAN, NAN],
                  [NAN, NAN, NAN, NAN, NAN, 9.0]], dtype=np.float32)
    out = fill_nearest(d)
    assert out.dtype == np.float32 and np.isfinite(out).all()
    assert out[0].tolist() == [5, 5, 5, 2, 2, 2]
    assert out[2, 5] == 9.0 and out[1, 5] in (2.0, 9.0) and out[2, 0] == 5.0
    assert np.isnan(fill_nearest(np.full((2, 3), NAN))).all()
    assert np.array_equal(fill_nearest(d[:1, 1:2]), d[:1, 1:2])


def test_background_fill_takes_the_farther_neighbour_of_the_row():
    d = np.array([[NAN, 5.0, NAN, NAN, 2.0, NAN],
                  [NAN, NAN, 7.0, NAN, NAN, NAN],
                  [NAN, NAN, NAN, NAN, NAN, NAN]], dtype=np.float32)
    out = fill_background(d)
    assert out[0].tolist() == [5, 5, 2, 2, 2, 2]  # the hole between 5 and 2 takes 2 (background)
    assert out[1].tolist() == [7] * 6
    assert np.isfinite(out[2]).all()  # an empty row: nearest fill


def test_oracle_constant_is_the_median_of_valid_gt():
    gt = np.array([[0.0, 1.0, 2.0], [3.0, NAN, 250.0]], dtype=np.float32)
    assert oracle_constant(gt) == 2.0  # 0, NaN and >= 192 are not valid
    assert np.isnan(oracle_constant(np.zeros((2, 2))))
    with pytest.raises(ShapeError, match="one disparity map"):
        fill_nearest(np.zeros((1, 2, 2)))
