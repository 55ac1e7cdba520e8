"""Issue 14 matchers: no texture gives no answer; impossible ranges and empty stacks raise typed errors."""

import numpy as np
import pytest

from hybridstereo import EventStream, ShapeError
from hybridstereo.classical import ClassicalError, census_sgm, sgm
from hybridstereo.classical._sgm import textured


def test_sgm_answers_nothing_without_texture():
    flat = np.full((40, 80), 7, np.uint8)
    assert np.isnan(sgm(flat, flat, max_disp=16)).all()
    empty = EventStream.empty(80, 40)
    assert np.isnan(sgm(empty, empty, max_disp=16, times_us=[1000, 2000], window_us=1000)).all()


def test_sgm_keeps_answers_where_only_part_of_the_image_is_flat():
    rng = np.random.default_rng(0)
    left = (rng.random((40, 120)) * 255).astype(np.uint8)
    left[:, 60:] = 9
    d = sgm(left, np.roll(left, -5, axis=1), max_disp=16)
    assert np.isnan(d[:, 64:]).all()
    assert np.nanmedian(d[:, 20:55]) == 5 and np.isfinite(d[:, 20:55]).mean() > 0.9


def test_textured_marks_windows_with_a_horizontal_change():
    img = np.zeros((9, 9), np.uint8)
    img[4, 4] = 1  # changes between x = 3|4 and 4|5: columns 3..5 of row 4, widened by the 3x3 window
    m = textured(img, 3)
    expected = np.zeros((9, 9), bool)
    expected[3:6, 2:7] = True
    np.testing.assert_array_equal(m, expected)
    stripes = np.repeat(np.arange(9, dtype=np.uint8)[:, None], 9, axis=1)  # varies along y only
    assert not textured(stripes, 5).any()


@pytest.mark.parametrize("width, max_disp, ok", [(60, 64, False), (64, 64, False), (66, 48, True), (66, 64, False),
                                                 (67, 64, True)])
def test_sgm_range_wider_than_the_image_is_a_typed_error(width, max_disp, ok):
    img = (np.random.default_rng(1).random((20, width)) * 255).astype(np.uint8)
    if ok:
        assert sgm(img, img, max_disp=max_disp).shape == (20, width)
    else:
        with pytest.raises(ClassicalError, match=f"found width {width}: lower max_disp"):
            sgm(img, img, max_disp=max_disp)


@pytest.mark.parametrize("matcher", [sgm, census_sgm])
def test_empty_stacks_and_empty_times_are_typed_errors(matcher):
    none = np.zeros((0, 1, 20, 40), np.uint8)
    with pytest.raises(ShapeError, match="N = 0"):
        matcher(none, none, max_disp=16)
    empty = EventStream.empty(40, 20)
    with pytest.raises(ShapeError, match="N = 0"):
        matcher(empty, empty, max_disp=16, times_us=[], window_us=1000)
