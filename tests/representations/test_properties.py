"""Property-based checks (hypothesis) on small random streams and bins."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from hybridstereo.events import EventStream
from hybridstereo.representations import count_image, event_stack, time_surface, voxel_grid
from hybridstereo.representations import _reference as ref

W, H = 6, 5


@st.composite
def streams(draw):
    n = draw(st.integers(0, 40))
    x = draw(st.lists(st.integers(0, W - 1), min_size=n, max_size=n))
    y = draw(st.lists(st.integers(0, H - 1), min_size=n, max_size=n))
    t = sorted(draw(st.lists(st.integers(-50, 300), min_size=n, max_size=n)))
    p = draw(st.lists(st.integers(0, 1), min_size=n, max_size=n))
    return EventStream.from_arrays(x=np.array(x, dtype=np.int64), y=np.array(y, dtype=np.int64),
                                   t=np.array(t, dtype=np.int64), p=np.array(p, dtype=np.uint8),
                                   width=W, height=H)


bin_ends = st.lists(st.integers(-100, 400), min_size=1, max_size=4)
windows = st.integers(1, 200)


@settings(max_examples=40, deadline=None)
@given(streams(), bin_ends, windows)
def test_counts_conserve_events_and_match_reference(s, ends, window):
    c = count_image(s, times_us=ends, window_us=window)
    bounds = s.bin_bounds(ends, window)
    np.testing.assert_array_equal(c, ref.count_image(s.events, bounds, H, W))
    np.testing.assert_array_equal(c.sum(axis=(1, 2, 3)), bounds[:, 1] - bounds[:, 0])
    assert count_image(s).sum() == len(s)


@settings(max_examples=40, deadline=None)
@given(streams(), bin_ends, windows, st.integers(1, 6))
def test_voxel_grid_sums_to_signed_count(s, ends, window, num_bins):
    v = voxel_grid(s, num_bins=num_bins, times_us=ends, window_us=window)
    c = count_image(s, times_us=ends, window_us=window)
    np.testing.assert_allclose(v.sum(axis=1), c[:, 1] - c[:, 0], atol=1e-5)
    bounds = s.bin_bounds(ends, window)
    expected = ref.voxel_grid(s.events, bounds, np.asarray(ends) - window, np.full(len(ends), window),
                              H, W, num_bins, True)
    np.testing.assert_allclose(v, expected, rtol=1e-6, atol=1e-6)


@settings(max_examples=40, deadline=None)
@given(streams(), bin_ends, windows, st.integers(1, 5))
def test_stack_and_surface_match_reference(s, ends, window, num_stacks):
    bounds = s.bin_bounds(ends, window)
    np.testing.assert_array_equal(event_stack(s, num_stacks=num_stacks, times_us=ends, window_us=window),
                                  ref.event_stack(s.events, bounds, H, W, num_stacks))
    ts = time_surface(s, tau_us=50.0, times_us=ends, window_us=window)
    np.testing.assert_allclose(ts, ref.time_surface(s.events, bounds, np.asarray(ends), 50.0, H, W),
                               rtol=1e-6, atol=1e-6)
    assert ((ts > 0) & (ts <= 1)).sum() == (ts != 0).sum()
