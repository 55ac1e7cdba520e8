"""One layout rule for representations and matchers, and the OpenCV-style matcher objects (issue 18)."""

import numpy as np
import pytest

import hybridstereo as hs
from hybridstereo import EventStream, ShapeError
from hybridstereo.classical import (CensusMatcher, CensusSettings, ClassicalError, SGBMMatcher, SGBMSettings,
                                    StereoMatcher, census_sgm, sgm)
from hybridstereo.representations import count_image, to_single_channel

SHIFT = 6


def _pair(rng, shape=(40, 96)):
    left = (rng.random(shape) * 255).astype(np.uint8)
    return left, np.roll(left, -SHIFT, axis=-1)  # right sees x - SHIFT


def _streams(rng, n=4000, w=96, h=40):
    x = rng.integers(SHIFT, w, n)
    y = rng.integers(0, h, n)
    t = np.sort(rng.integers(0, 50_000, n))
    p = rng.integers(0, 2, n)
    left = EventStream.from_arrays(x=x, y=y, t=t, p=p, width=w, height=h)
    right = EventStream.from_arrays(x=x - SHIFT, y=y, t=t, p=p, width=w, height=h)
    return left, right


@pytest.mark.parametrize("matcher", [sgm, census_sgm])
def test_a_two_channel_count_image_raises_instead_of_being_two_frames(rng, matcher):
    left, right = _streams(rng)
    counts_l, counts_r = count_image(left), count_image(right)  # [2, H, W]
    with pytest.raises(ShapeError, match=r"C = 2 channels.*to_single_channel"):
        matcher(counts_l, counts_r, max_disp=16)
    with pytest.raises(ShapeError, match=r"\[N, C, H, W\] batch with C = 2"):
        matcher(counts_l[None], counts_r[None], max_disp=16)
    # reduced, the same image is matched (the channel axis stays: [1, H, W])
    d = matcher(to_single_channel(counts_l), to_single_channel(counts_r), max_disp=16)
    assert d.shape == (40, 96)


@pytest.mark.parametrize("matcher", [sgm, census_sgm])
def test_a_channels_last_picture_raises_shape_error(rng, matcher):
    left, right = _pair(rng)
    rgb_l, rgb_r = np.repeat(left[..., None], 3, -1), np.repeat(right[..., None], 3, -1)  # [H, W, 3]
    with pytest.raises(ShapeError, match=r"channels-last \[H, W, C\] image \(C = 3\)"):
        matcher(rgb_l, rgb_r, max_disp=16)
    with pytest.raises(ShapeError, match="channels-last"):
        SGBMMatcher.create(max_disp=16).compute(rgb_l, rgb_r)


@pytest.mark.parametrize("matcher", [sgm, census_sgm])
def test_scalar_time_gives_one_map_and_a_list_a_batch(rng, matcher):
    left, right = _streams(rng)
    one = matcher(left, right, times_us=50_000, window_us=50_000, max_disp=16)
    batch = matcher(left, right, times_us=[50_000], window_us=50_000, max_disp=16)
    assert one.shape == (40, 96) and batch.shape == (1, 40, 96)
    np.testing.assert_array_equal(one, batch[0])
    # the representation with a scalar time has no N axis either, and the matcher agrees with it
    img_l = to_single_channel(count_image(left, times_us=50_000, window_us=50_000))
    img_r = to_single_channel(count_image(right, times_us=50_000, window_us=50_000))
    assert img_l.shape == (1, 40, 96)
    np.testing.assert_array_equal(matcher(img_l, img_r, max_disp=16), one)


def test_batches_are_n_1_h_w(rng):
    pairs = [_pair(rng) for _ in range(3)]
    left = np.stack([a for a, _ in pairs])[:, None]
    right = np.stack([b for _, b in pairs])[:, None]
    d = census_sgm(left, right, max_disp=16)
    assert d.shape == (3, 40, 96)
    np.testing.assert_array_equal(d[2], census_sgm(pairs[2][0], pairs[2][1], max_disp=16))


@pytest.mark.parametrize("cls, function, kwargs", [
    (SGBMMatcher, sgm, dict(max_disp=16, mode="3way")),
    (CensusMatcher, census_sgm, dict(max_disp=16, paths=3)),
])
def test_matcher_objects_equal_the_functions_and_find_the_shift(rng, cls, function, kwargs):
    left, right = _pair(rng)
    m = cls.create(**kwargs)
    assert isinstance(m, StereoMatcher) and m.settings == cls.settings_type(**kwargs)
    d, c = m.compute(left, right, return_confidence=True)
    assert d.dtype == np.float32 and d.shape == c.shape == left.shape
    np.testing.assert_array_equal(d, function(left, right, **kwargs))
    np.testing.assert_array_equal(c, function(left, right, return_confidence=True, **kwargs)[1])
    assert np.nanmedian(d[:, 30:90]) == pytest.approx(SHIFT, abs=0.25)
    np.testing.assert_array_equal(m.compute(left[None], right[None]), d)  # [1, H, W] is one image too
    # any numeric dtype goes through the functions' per-image normalisation
    np.testing.assert_array_equal(m.compute(left.astype(np.float32), right.astype(np.float32)),
                                  function(left.astype(np.float32), right.astype(np.float32), **kwargs))


def test_matcher_objects_check_their_inputs(rng):
    left, right = _pair(rng)
    with pytest.raises(ClassicalError, match="expected SGBMSettings"):
        SGBMMatcher(CensusSettings())
    with pytest.raises(ClassicalError, match="max_disp"):
        SGBMMatcher.create(max_disp=0)
    with pytest.raises(ClassicalError, match="return_confidence"):
        CensusMatcher.create(max_disp=16).compute(left, right, return_confidence=1)
    with pytest.raises(ShapeError, match="does not match left"):
        CensusMatcher.create(max_disp=16).compute(left, right[:, :-1])
    assert "SGBMMatcher(SGBMSettings(max_disp=16" in repr(SGBMMatcher(SGBMSettings(max_disp=16)))
    assert hs.SGBMMatcher is SGBMMatcher and hs.CensusMatcher is CensusMatcher
