"""Frame selection for events + frames: subsampling a recorded rate, the newest frame at or before a label."""

import numpy as np
import pytest

from hybridstereo.learned import ModelSettingsError
from hybridstereo.learned._frames import newest_frames, subsample_frames

AT_30_HZ = np.round(np.arange(1, 31) * 1e6 / 30).astype(np.int64)  # the simulator's frame times over 1 s


@pytest.mark.parametrize("rate", [5, 10, 15, 30])
def test_subsampling_30_hz_keeps_what_a_camera_at_the_rate_takes(rate):
    kept = AT_30_HZ[subsample_frames(AT_30_HZ, rate)]
    np.testing.assert_array_equal(kept, np.round(np.arange(1, rate + 1) * 1e6 / rate).astype(np.int64))


def test_subsampling_a_rate_that_does_not_divide_keeps_the_mean_rate():
    at_15 = np.round(np.arange(1, 16) * 1e6 / 15).astype(np.int64)
    kept = at_15[subsample_frames(at_15, 10)]
    assert kept.size == 10 and kept[-1] == 1_000_000 and np.all(np.diff(kept) > 0)
    np.testing.assert_array_equal(subsample_frames(at_15, 60), np.arange(15))  # above the recorded rate: all
    assert subsample_frames([], 5).size == 0
    with pytest.raises(ModelSettingsError):
        subsample_frames(at_15, 0)
    with pytest.raises(ModelSettingsError, match="sorted"):
        subsample_frames(at_15[::-1], 5)


def test_newest_frame_at_or_before_each_label():
    index, age = newest_frames([100, 200, 300], [50, 100, 250, 400])
    np.testing.assert_array_equal(index, [-1, 0, 1, 2])
    np.testing.assert_array_equal(age, [np.inf, 0, 50, 100])
    assert age.dtype == np.float32
    index, age = newest_frames([], [10])
    assert index.tolist() == [-1] and np.isinf(age).all()
