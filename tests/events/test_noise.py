"""Noise filters: known answers, a plain-Python reference, and dv-processing."""

from datetime import timedelta

import numpy as np
import pytest

from hybridstereo import EventFormatError
from hybridstereo._errors import ShapeError
from hybridstereo.events import (
    EventStream,
    background_activity_filter,
    detect_hot_pixels,
    hot_pixel_filter,
    refractory_filter,
)

W, H = 12, 9


def stream(events, width=W, height=H):
    x, y, t, p = (np.array(c) for c in zip(*events))
    return EventStream.from_arrays(x=x, y=y, t=t, p=p.astype(np.uint8), width=width, height=height)


def random_stream(n, seed, t_max, width=W, height=H, t0=0):
    rng = np.random.default_rng(seed)
    t = np.sort(rng.integers(t0, t0 + t_max, n))
    return EventStream.from_arrays(
        x=rng.integers(0, width, n), y=rng.integers(0, height, n), t=t,
        p=rng.integers(0, 2, n).astype(np.uint8), width=width, height=height,
    )


# ----------------------------------------------------------------------------- plain references
def ref_refractory(s, period, from_kept):
    last, keep = {}, []
    for x, y, t in zip(s.x.tolist(), s.y.tolist(), s.t.tolist()):
        ok = (x, y) not in last or t - last[(x, y)] >= period
        keep.append(ok)
        if ok or not from_kept:
            last[(x, y)] = t
    return np.array(keep, dtype=bool)


def ref_background_activity(s, window):
    last, keep = {}, []
    for x, y, t in zip(s.x.tolist(), s.y.tolist(), s.t.tolist()):
        keep.append(any(
            (x + dx, y + dy) in last and t - last[(x + dx, y + dy)] < window
            for dx in (-1, 0, 1) for dy in (-1, 0, 1) if (dx, dy) != (0, 0)
        ))
        last[(x, y)] = t
    return np.array(keep, dtype=bool)


# ----------------------------------------------------------------------------- refractory
def test_refractory_known_answer():
    s = stream([(1, 1, 0, 1), (1, 1, 50, 0), (1, 1, 100, 1), (1, 1, 160, 1), (1, 1, 250, 1)])
    # last_event: 0 kept; 50 (dt 50) dropped; 100 (dt 50 from the dropped one) dropped;
    # 160 (dt 60) dropped; 250 (dt 90) dropped with period 100 -> only the first survives
    np.testing.assert_array_equal(refractory_filter(s, refractory_us=100).t, [0])
    # last_kept: 0 kept, 100 kept (dt 100 from 0), 160 dropped, 250 kept (dt 150 from 100)
    np.testing.assert_array_equal(refractory_filter(s, refractory_us=100, measure_from="last_kept").t, [0, 100, 250])


def test_refractory_pixels_independent_and_polarity_shared():
    s = stream([(0, 0, 0, 1), (1, 0, 1, 1), (0, 0, 2, 0), (0, 0, 20, 0)])
    out = refractory_filter(s, refractory_us=10)
    np.testing.assert_array_equal(out.t, [0, 1, 20])


@pytest.mark.parametrize("mode", ["last_event", "last_kept"])
def test_refractory_matches_reference(mode):
    s = random_stream(5_000, 1, 20_000)
    expected = s.events[ref_refractory(s, 500, mode == "last_kept")]
    np.testing.assert_array_equal(refractory_filter(s, refractory_us=500, measure_from=mode).events, expected)


# ----------------------------------------------------------------------------- background activity
def test_background_activity_known_answer():
    s = stream([
        (5, 5, 100, 1),   # no neighbour yet -> dropped
        (6, 6, 150, 0),   # diagonal neighbour fired 50 µs ago -> kept
        (6, 6, 160, 1),   # only its own pixel fired (and (5, 5) 60 µs ago) -> kept via (5, 5)
        (8, 6, 170, 1),   # two columns away -> dropped
        (5, 5, 400, 1),   # neighbours last fired 240 µs ago -> dropped
        (0, 0, 410, 1), (1, 0, 410, 1),  # equal time: the second is supported by the first
    ])
    out = background_activity_filter(s, time_window_us=100)
    np.testing.assert_array_equal(out.t, [150, 160, 410])
    np.testing.assert_array_equal(out.x, [6, 6, 1])


def test_background_activity_own_pixel_does_not_support():
    s = stream([(3, 3, 0, 1), (3, 3, 1, 1), (3, 3, 2, 0)])
    assert len(background_activity_filter(s, time_window_us=1000)) == 0


def test_background_activity_matches_reference_including_borders():
    s = random_stream(6_000, 2, 30_000)
    expected = s.events[ref_background_activity(s, 400)]
    np.testing.assert_array_equal(background_activity_filter(s, time_window_us=400).events, expected)


def test_background_activity_keeps_a_moving_edge_drops_isolated_noise():
    # a vertical edge sweeping one column every 100 µs: every event but those of
    # the first column has a neighbour 100 µs (or 0 µs) earlier
    width, height = 346, 260
    cols = np.arange(width)
    x = np.repeat(cols, height)
    y = np.tile(np.arange(height), width)
    t = 1_000 + 100 * x
    signal = EventStream.from_arrays(x=x, y=y, t=t, p=np.ones(x.size, np.uint8), width=width, height=height)
    rng = np.random.default_rng(5)
    n = 500
    noise = EventStream.from_arrays(
        x=rng.integers(0, width, n), y=rng.integers(0, height, n), t=np.sort(rng.integers(0, 40_000, n)),
        p=np.zeros(n, np.uint8), width=width, height=height)  # OFF: tells noise from signal
    out = background_activity_filter(EventStream.concatenate([signal, noise]), time_window_us=300)
    kept_signal = int((out.p == 1).sum())
    assert kept_signal >= len(signal) - 1  # only the very first event lacks support
    assert (out.p == 0).sum() < 0.05 * n


# ----------------------------------------------------------------------------- hot pixels
def test_hot_pixel_detection_and_filter():
    base = random_stream(2_000, 3, 10_000)
    hot = stream([(4, 7, t, 1) for t in range(0, 10_000, 20)])  # 500 events at one pixel
    s = EventStream.concatenate([base, hot])
    mask = detect_hot_pixels(s, factor=10.0, min_events=10)
    assert mask.shape == (H, W) and mask.dtype == bool
    assert mask.sum() == 1 and mask[7, 4]
    out = hot_pixel_filter(s)
    assert len(out) == len(s) - mask_count(s, 4, 7)
    assert not ((out.x == 4) & (out.y == 7)).any()


def mask_count(s, x, y):
    return int(((s.x == x) & (s.y == y)).sum())


def test_hot_pixel_min_events_guards_short_recordings():
    s = stream([(0, 0, 0, 1), (0, 0, 1, 1), (1, 1, 2, 1)])  # median 1.5, pixel (0, 0) has 2
    assert not detect_hot_pixels(s, factor=1.1, min_events=10).any()
    assert detect_hot_pixels(s, factor=1.1, min_events=2)[0, 0]


def test_hot_pixel_given_mask_and_errors():
    s = random_stream(500, 4, 1_000)
    mask = np.zeros((H, W), dtype=bool)
    mask[2, 3] = True
    out = hot_pixel_filter(s, mask=mask)
    np.testing.assert_array_equal(out.events, s.events[~((s.x == 3) & (s.y == 2))])
    with pytest.raises(ShapeError, match="mask"):
        hot_pixel_filter(s, mask=np.zeros((W, H), dtype=bool))
    with pytest.raises(ShapeError, match="bool"):
        hot_pixel_filter(s, mask=np.zeros((H, W), dtype=np.uint8))
    with pytest.raises(EventFormatError, match="factor"):
        detect_hot_pixels(s, factor=1.0)
    with pytest.raises(EventFormatError, match="min_events"):
        detect_hot_pixels(s, min_events=0)


# ----------------------------------------------------------------------------- shared behaviour
FILTERS = [
    lambda s: refractory_filter(s, refractory_us=100),
    lambda s: background_activity_filter(s, time_window_us=100),
    lambda s: hot_pixel_filter(s),
]


@pytest.mark.parametrize("apply", FILTERS)
def test_empty_stream_and_input_unchanged(apply):
    empty = EventStream.empty(W, H)
    out = apply(empty)
    assert len(out) == 0 and (out.width, out.height) == (W, H)
    s = random_stream(300, 6, 2_000)
    before = s.events.copy()
    out = apply(s)
    np.testing.assert_array_equal(s.events, before)
    assert isinstance(out, EventStream) and out.events is not s.events


@pytest.mark.parametrize("call, match", [
    (lambda s: refractory_filter(s, refractory_us=0), "refractory_us"),
    (lambda s: refractory_filter(s, refractory_us=1.5), "refractory_us"),
    (lambda s: refractory_filter(s, refractory_us=10, measure_from="kept"), "measure_from"),
    (lambda s: background_activity_filter(s, time_window_us=-1), "time_window_us"),
    (lambda s: background_activity_filter(s.events, time_window_us=10), "EventStream"),
])
def test_bad_arguments(call, match):
    with pytest.raises(EventFormatError, match=match):
        call(random_stream(10, 0, 100))


# ----------------------------------------------------------------------------- dv-processing
def to_dv(s):
    dv = pytest.importorskip("dv_processing")
    store = dv.EventStore()
    for t, x, y, p in zip(s.t.tolist(), s.x.tolist(), s.y.tolist(), s.p.tolist()):
        store.push_back(t, x, y, bool(p))
    return dv, store


def from_dv(store):
    a = store.numpy()
    return np.stack([a["timestamp"], a["x"], a["y"], a["polarity"]], axis=1).astype(np.int64)


def as_rows(s):
    return np.stack([s.t, s.x, s.y, s.p], axis=1).astype(np.int64)


@pytest.mark.parametrize("window_us", [200, 2_000])
def test_background_activity_identical_to_dv_processing(window_us):
    """Identical output to ``dv.noise.BackgroundActivityNoiseFilter``.

    dv-processing starts every pixel's memory at t = 0, so it keeps unsupported
    events with ``t < window``; the test stream starts at t >= window, where both
    rules coincide (see :func:`background_activity_filter`).
    """
    s = random_stream(8_000, 11, 40_000, width=30, height=20, t0=window_us)
    dv, store = to_dv(s)
    f = dv.noise.BackgroundActivityNoiseFilter((30, 20), backgroundActivityDuration=timedelta(microseconds=window_us))
    f.accept(store)
    theirs = from_dv(f.generateEvents())
    ours = as_rows(background_activity_filter(s, time_window_us=window_us))
    assert 0 < len(ours) < len(s)
    np.testing.assert_array_equal(ours, theirs)


def test_hot_pixel_mask_identical_to_dv_event_mask_filter():
    """Same events as ``dv.EventMaskFilter`` (which keeps pixels whose mask is non-zero).

    dv-processing's Python API (2.0.4) has no RefractoryPeriodFilter binding, so
    the refractory filter is checked against the plain reference above, with the
    rule of dv-processing's C++ filter (``measure_from="last_event"``).
    """
    s = random_stream(4_000, 12, 10_000, width=30, height=20)
    hot = np.zeros((20, 30), dtype=bool)
    hot[[1, 5, 19], [0, 29, 7]] = True
    dv, store = to_dv(s)
    f = dv.EventMaskFilter(np.where(hot, 0, 255).astype(np.uint8))
    f.accept(store)
    np.testing.assert_array_equal(as_rows(hot_pixel_filter(s, mask=hot)), from_dv(f.generateEvents()))
