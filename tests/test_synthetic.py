"""The known-answer pair generator: right twins sit at round(x - d)."""

import numpy as np
import pytest

import hybridstereo
from hybridstereo import ShapeError
from hybridstereo.synthetic import blinking_dot_pair, slanted_plane_disparity


def test_right_twin_at_shifted_column(slanted_pair):
    left, right, gt = slanted_pair
    assert len(left) == len(right) > 10_000
    ys, xs = np.nonzero(np.isfinite(gt))
    expected = {(int(y), int(np.rint(x - gt[y, x]))) for y, x in zip(ys, xs)}
    assert {(int(y), int(x)) for y, x in zip(right.y, right.x)} == expected
    assert {(int(y), int(x)) for y, x in zip(left.y, left.x)} == set(zip(ys.tolist(), xs.tolist()))


def test_edges_alternate_polarity_at_twice_fmod():
    disp = np.full((20, 30), 4.0, dtype=np.float32)
    left, _, _ = blinking_dot_pair(disp, duration_us=100_000, f_mod_hz=60.0, jitter_us=0.0, rng=3)
    y, x = int(left.y[0]), int(left.x[0])
    pixel = left[(left.x == x) & (left.y == y)]
    assert len(pixel) == 12  # 2 · 60 Hz · 0.1 s
    assert pixel.p.tolist() == [1, 0] * 6


def test_noise_rate_and_seed():
    disp = np.full((40, 50), 3.0)
    a = blinking_dot_pair(disp, dot_density=0.0, noise_hz=5.0, duration_us=1_000_000, rng=7)
    b = blinking_dot_pair(disp, dot_density=0.0, noise_hz=5.0, duration_us=1_000_000, rng=7)
    assert a[0].equals(b[0]) and a[1].equals(b[1])
    assert abs(len(a[0]) - 5.0 * 40 * 50) < 4 * np.sqrt(5.0 * 40 * 50)


def test_bad_disparity_shape():
    with pytest.raises(ShapeError, match=r"\[H, W\]"):
        blinking_dot_pair(np.zeros(5))


def test_plane_values():
    d = slanted_plane_disparity(4, 5, d0=10, dx=1, dy=2)
    assert d.dtype == np.float32 and d[3, 4] == 10 + 4 + 6


def test_top_level_lazy_names():
    assert hybridstereo.EventStream is hybridstereo.events.EventStream
    with pytest.raises(AttributeError):
        hybridstereo.no_such_name
