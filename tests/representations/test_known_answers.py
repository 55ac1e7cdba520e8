"""Known answers of every representation on hand-built streams."""

import numpy as np
import pytest

from hybridstereo.events import EventStream
from hybridstereo.representations import (
    IMAGENET_MEAN,
    IMAGENET_STD,
    binary_image,
    count_image,
    event_stack,
    paper_image,
    surface_of_active_events,
    time_surface,
    voxel_grid,
)

W, H = 5, 4


def stream(events):
    """events: list of (x, y, t_us, p)."""
    if not events:
        return EventStream.empty(W, H)
    x, y, t, p = (np.array(c) for c in zip(*events))
    return EventStream.from_arrays(x=x, y=y, t=t, p=p.astype(np.uint8), width=W, height=H)


TINY = stream([(0, 0, 10, 1), (0, 0, 20, 1), (4, 3, 30, 0), (2, 1, 40, 1), (2, 1, 50, 0)])


def test_count_image_channels_are_off_then_on():
    c = count_image(TINY)
    assert c.shape == (2, H, W) and c.dtype == np.float32
    assert c[1, 0, 0] == 2 and c[0, 3, 4] == 1 and c[1, 1, 2] == 1 and c[0, 1, 2] == 1
    assert c.sum() == 5


def test_binary_image():
    b = binary_image(TINY)
    assert b.dtype == np.float32 and b[1, 0, 0] == 1 and b.sum() == 4


def test_paper_image_colours_and_off_overwrites_on():
    img = paper_image(TINY, normalize=False)
    assert img.shape == (3, H, W) and img.dtype == np.float32
    np.testing.assert_array_equal(img[:, 0, 0], [1, 0, 0])  # ON only: red
    np.testing.assert_array_equal(img[:, 3, 4], [0, 0, 1])  # OFF only: blue
    np.testing.assert_array_equal(img[:, 1, 2], [0, 0, 1])  # ON then OFF: blue
    np.testing.assert_array_equal(img[:, 2, 2], [1, 1, 1])  # nothing: white
    # OFF before ON still ends blue: the rule does not depend on event order
    flipped = paper_image(stream([(2, 1, 40, 0), (2, 1, 50, 1)]), normalize=False)
    np.testing.assert_array_equal(flipped[:, 1, 2], [0, 0, 1])


def test_paper_image_imagenet_normalisation():
    img = paper_image(TINY)
    mean, std = np.array(IMAGENET_MEAN), np.array(IMAGENET_STD)
    np.testing.assert_allclose(img[:, 2, 2], (1 - mean) / std, rtol=1e-6)
    np.testing.assert_allclose(img[:, 0, 0], (np.array([1, 0, 0]) - mean) / std, rtol=1e-6)


def test_voxel_grid_bilinear_in_time_over_the_window():
    # window [0, 100): with 5 bins, tau = 4 t / 100
    s = stream([(1, 1, 0, 1), (1, 1, 25, 0), (3, 2, 60, 1)])
    v = voxel_grid(s, num_bins=5, times_us=[100], window_us=100)[0]
    assert v.shape == (5, H, W) and v.dtype == np.float32
    # t=0 -> tau 0: +1 into bin 0; t=25 -> tau 1: -1 into bin 1
    np.testing.assert_allclose(v[:, 1, 1], [1, -1, 0, 0, 0], atol=1e-7)
    # t=60 -> tau 2.4: 0.6 into bin 2, 0.4 into bin 3
    np.testing.assert_allclose(v[:, 2, 3], [0, 0, 0.6, 0.4, 0], atol=1e-7)
    assert np.count_nonzero(v) == 4
    unsigned = voxel_grid(s, num_bins=5, times_us=[100], window_us=100, signed=False)[0]
    np.testing.assert_allclose(unsigned[:, 1, 1], [1, 1, 0, 0, 0], atol=1e-7)


def test_voxel_grid_single_bin_is_signed_count():
    v = voxel_grid(TINY, num_bins=1)
    c = count_image(TINY)
    np.testing.assert_array_equal(v[0], c[1] - c[0])


def test_voxel_grid_unbatched_window_is_first_to_last_plus_one():
    s = stream([(0, 0, 100, 1), (1, 0, 150, 1)])  # window [100, 151), tau = 2 (t - 100) / 51
    v = voxel_grid(s, num_bins=3)
    np.testing.assert_allclose(v[:, 0, 1], [0, 1 - (100 / 51 - 1), 100 / 51 - 1], rtol=1e-6)


def test_time_surface_decay_and_default_reference():
    s = stream([(0, 0, 0, 1), (0, 0, 500, 1), (1, 0, 800, 0)])
    ts = time_surface(s, tau_us=1000.0, times_us=[1000], window_us=1000)[0]
    np.testing.assert_allclose(ts[1, 0, 0], np.exp(-0.5), rtol=1e-6)  # latest ON at 500
    np.testing.assert_allclose(ts[0, 0, 1], np.exp(-0.2), rtol=1e-6)
    assert ts[0, 0, 0] == 0 and np.count_nonzero(ts) == 2
    # unbatched: reference = window end = t_last + 1
    np.testing.assert_allclose(time_surface(s, tau_us=1000.0)[0, 0, 1], np.exp(-1 / 1000), rtol=1e-6)
    np.testing.assert_allclose(time_surface(s, tau_us=1000.0, t_ref_us=2800)[0, 0, 1], np.exp(-2.0), rtol=1e-6)


def test_surface_of_active_events_last_timestamp_nan_elsewhere():
    sae = surface_of_active_events(TINY)
    assert sae.dtype == np.float64
    assert sae[1, 0, 0] == 20 and sae[0, 3, 4] == 30 and sae[1, 1, 2] == 40 and sae[0, 1, 2] == 50
    assert np.isnan(sae).sum() == 2 * H * W - 4


def test_event_stack_halving_newest_events():
    # 8 events at distinct pixels: stacks use the newest 8, 4, 2, 1 events
    ev = [(i % W, i // W, 10 * i, i % 2) for i in range(8)]
    st = event_stack(stream(ev), num_stacks=4)
    assert st.shape == (4, H, W) and st.dtype == np.float32
    assert [np.count_nonzero(st[k]) for k in range(4)] == [8, 4, 2, 1]
    # the newest event (i = 7, ON) at (x=2, y=1) is in every stack
    np.testing.assert_array_equal(st[:, 1, 2], [1, 1, 1, 1])
    assert st[0, 0, 0] == -1 and st[1, 0, 0] == 0  # i = 0 (OFF) only in the densest stack


def test_event_stack_keeps_newest_polarity_per_pixel():
    s = stream([(0, 0, 0, 1), (0, 0, 1, 0), (1, 1, 2, 1), (2, 2, 3, 1)])
    st = event_stack(s, num_stacks=2)  # newest 4, newest 2 events
    assert st[0, 0, 0] == -1 and st[1, 0, 0] == 0 and st[1, 1, 1] == 1 and st[1, 2, 2] == 1


def test_event_stack_num_events_takes_the_newest():
    ev = [(i % W, i // W, 10 * i, 1) for i in range(8)]
    st = event_stack(stream(ev), num_stacks=1, num_events=3)
    assert np.count_nonzero(st) == 3 and st[0, 1, 2] == 1 and st[0, 0, 0] == 0
    batched = event_stack(stream(ev), num_stacks=1, num_events=3, times_us=[25, 1000])
    assert np.count_nonzero(batched[0]) == 3 and batched[0, 0, 0, 0] == 1  # events 0..2 (t < 25)
    np.testing.assert_array_equal(batched[1], st)


def test_bins_are_half_open_and_end_at_times():
    s = stream([(0, 0, 100, 1), (1, 0, 199, 1), (2, 0, 200, 1)])
    c = count_image(s, times_us=[200, 300, 100], window_us=100)
    assert c.shape == (3, 2, H, W)
    np.testing.assert_array_equal(c[0, 1, 0, :3], [1, 1, 0])  # t == 200 is the next bin's
    np.testing.assert_array_equal(c[1, 1, 0, :3], [0, 0, 1])
    assert c[2].sum() == 0  # [0, 100): t == 100 excluded
    scalar = count_image(s, times_us=200, window_us=100)  # a scalar time never adds a leading axis
    assert scalar.shape == (2, H, W)
    np.testing.assert_array_equal(scalar, c[0])
    assert count_image(s, times_us=[200], window_us=100).shape == (1, 2, H, W)


EMPTY_CASES = [
    (count_image, {}, 2, 0.0),
    (binary_image, {}, 2, 0.0),
    (voxel_grid, {"num_bins": 3}, 3, 0.0),
    (time_surface, {"tau_us": 10.0}, 2, 0.0),
    (event_stack, {"num_stacks": 4}, 4, 0.0),
]


@pytest.mark.parametrize("func, kwargs, channels, fill", EMPTY_CASES)
def test_empty_stream_gives_zeros(func, kwargs, channels, fill):
    empty = EventStream.empty(W, H)
    out = func(empty, **kwargs)
    assert out.shape == (channels, H, W)
    assert np.all(out == fill)
    batched = func(TINY, times_us=[5, 1000, 10_000], window_us=5, **kwargs)
    assert batched.shape == (3, channels, H, W) and np.all(batched == fill)


def test_empty_stream_paper_and_sae():
    empty = EventStream.empty(W, H)
    assert np.all(paper_image(empty, normalize=False) == 1.0)
    assert np.isnan(surface_of_active_events(empty)).all()
    assert surface_of_active_events(empty, times_us=[1, 2], window_us=1).shape == (2, 2, H, W)


def test_blinking_dots_fire_three_on_three_off(slanted_pair):
    # 50 ms of a 60 Hz square wave: 6 edges (ON first), one event per dot pixel per edge
    left, _, gt = slanted_pair
    c = count_image(left)
    dots = np.isfinite(gt)
    np.testing.assert_array_equal(c[1][dots], 3)
    np.testing.assert_array_equal(c[0][dots], 3)
    assert c[:, ~dots].sum() == 0
    # the newest event of every dot is the OFF of the last edge
    stack = event_stack(left, num_stacks=1)
    assert (stack[0][dots] == -1).all()
    img = paper_image(left, normalize=False)
    assert (img[2][dots] == 1).all() and (img[0][dots] == 0).all()


SCALAR_CASES = EMPTY_CASES + [(paper_image, {}, 3, None), (surface_of_active_events, {}, 2, None),
                              (event_stack, {"num_stacks": 4, "num_events": 2}, 4, None)]


@pytest.mark.parametrize("func, kwargs, channels, _", SCALAR_CASES)
def test_a_scalar_time_never_adds_a_leading_axis(func, kwargs, channels, _):
    scalar = func(TINY, times_us=45, window_us=30, **kwargs)
    listed = func(TINY, times_us=[45], window_us=30, **kwargs)
    assert scalar.shape == (channels, H, W) and listed.shape == (1, channels, H, W)
    np.testing.assert_array_equal(scalar, listed[0])
