"""The fair protocol's fillers and floor: known answers."""

import numpy as np
import pytest

from hybridstereo import ShapeError
from hybridstereo.metrics import fill_background, fill_guided, fill_nearest, oracle_constant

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


def test_guided_fill_stops_at_the_guide_edge_where_nearest_does_not():
    h, w, edge = 40, 100, 46
    gt = np.where(np.arange(w) < edge, 10.0, 30.0)[None].repeat(h, 0).astype(np.float32)
    guide = np.where(np.arange(w) < edge, 40, 200)[None].repeat(h, 0).astype(np.uint8)  # the object's edge
    d = gt.copy()
    d[:, 38:62] = np.nan  # a hole across the edge, off-centre: nearest fills columns 46-49 from the left
    holes = np.isnan(d)
    guided = fill_guided(d, guide)
    assert np.isfinite(guided).all() and np.array_equal(guided[~holes], d[~holes])
    assert np.abs(guided - gt)[holes].max() < 0.01
    assert np.abs(fill_nearest(d) - gt)[holes].max() == 20.0  # the nearest answer is on the wrong side
    assert np.array_equal(fill_guided(gt, guide), gt)
    assert np.isnan(fill_guided(np.full((4, 4), NAN), np.zeros((4, 4), np.uint8))).all()
    with pytest.raises(ShapeError, match="guide"):
        fill_guided(d, guide.astype(np.float32))
    with pytest.raises(ShapeError, match="smoothness"):
        fill_guided(d, guide, smoothness=0)
