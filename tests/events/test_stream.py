"""EventStream: construction, conversion, validation, slicing, merging, filters."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hybridstereo import EVENT_DTYPE, EventFormatError, EventStream


def make(x, y, t, p, width=8, height=6, **kw):
    return EventStream.from_arrays(x=np.asarray(x), y=np.asarray(y), t=np.asarray(t), p=np.asarray(p),
                                   width=width, height=height, **kw)


def test_from_arrays_fields_and_dtype():
    s = make([1, 2, 3], [0, 5, 2], [10, 10, 20], [0, 1, 1])
    assert len(s) == 3 and (s.width, s.height, s.shape) == (8, 6, (6, 8))
    assert s.events.dtype == EVENT_DTYPE
    np.testing.assert_array_equal(s.x, [1, 2, 3])
    np.testing.assert_array_equal(s.y, [0, 5, 2])
    np.testing.assert_array_equal(s.t, [10, 10, 20])
    np.testing.assert_array_equal(s.p, [0, 1, 1])
    assert s.x.dtype == np.uint16 and s.t.dtype == np.int64 and s.p.dtype == np.uint8


def test_fields_are_read_only_and_inputs_untouched():
    x = np.array([3, 1], dtype=np.int32)
    t = np.array([5.0, 6.0])
    s = make(x, [0, 0], t, [1, 0])
    for field in (s.x, s.y, s.t, s.p, s.events):
        with pytest.raises(ValueError):
            field[0] = 0
    np.testing.assert_array_equal(x, [3, 1])
    np.testing.assert_array_equal(t, [5.0, 6.0])


def test_empty_stream_is_valid_everywhere():
    s = EventStream.empty(346, 260)
    assert len(s) == 0 and s.t_start_us is None
    assert len(s.window(0, 100)) == 0
    assert s.bin_bounds([10, 20], 5).tolist() == [[0, 0], [0, 0]]
    assert len(EventStream.concatenate([s, s])) == 0
    assert len(make([], [], [], [])) == 0


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(x=[0, 8], y=[0, 0], t=[0, 1], p=[0, 0]), "field 'x' has value 8 at index 1"),
        (dict(x=[0, 0], y=[-1, 0], t=[0, 1], p=[0, 0]), "field 'y' has value -1 at index 0"),
        (dict(x=[0, 0, 0], y=[0, 0, 0], t=[5, 7, 6], p=[0, 0, 0]), "field 't' decreases at index 2"),
        (dict(x=[0, 0], y=[0, 0], t=[0, 1], p=[0, 2]), "field 'p' has value 2 at index 1"),
        (dict(x=[0, 0], y=[0, 0], t=[0, 1], p=[-1, 1]), "polarity='pm1'"),
        (dict(x=[0.5, 0], y=[0, 0], t=[0, 1], p=[0, 0]), "non-integral value 0.5 at index 0"),
        (dict(x=[0, 0], y=[0], t=[0, 1], p=[0, 0]), "field 'y' has 1 values but 'x' has 2"),
        (dict(x=[0], y=[0], t=[np.nan], p=[0], t_unit="s"), "non-finite value"),
        (dict(x=[0], y=[0], t=[1e300], p=[0], t_unit="s"), "does not fit int64"),
        (dict(x=["a"], y=[0], t=[0], p=[0]), "expected numbers"),
    ],
)
def test_malformed_input_names_field_and_index(kwargs, message):
    with pytest.raises(EventFormatError, match=message.replace("(", r"\(").replace(")", r"\)")):
        make(**kwargs)


def test_error_names_the_source():
    with pytest.raises(EventFormatError, match="^rec.h5: field 'x'"):
        make([9], [0], [0], [0], source="rec.h5")


def test_sensor_size_is_checked():
    with pytest.raises(EventFormatError, match="width"):
        make([0], [0], [0], [0], width=0)
    with pytest.raises(EventFormatError, match="height"):
        make([0], [0], [0], [0], height=70000)


def test_conventions_converted_only_when_named():
    s = make([1, 2], [0, 0], [0.0000015, 0.25], [-1, 1], t_unit="s", polarity="pm1")
    np.testing.assert_array_equal(s.t, [2, 250_000])
    np.testing.assert_array_equal(s.p, [0, 1])
    b = make([1, 2], [0, 0], [1, 2], np.array([True, False]), polarity="bool")
    np.testing.assert_array_equal(b.p, [1, 0])
    with pytest.raises(EventFormatError, match="polarity='bool' needs a bool array"):
        make([1], [0], [1], [1], polarity="bool")
    off = make([1, 2], [0, 0], np.array([0, 4_000_000_000], dtype=np.uint32), [0, 1], t_offset_us=10**12)
    np.testing.assert_array_equal(off.t, [10**12, 10**12 + 4_000_000_000])
    ms = make([1], [0], [1.5], [1], t_unit="ms")
    assert ms.t[0] == 1500
    ns = make([1], [0], [2_499], [1], t_unit="ns")
    assert ns.t[0] == 2
    swapped = make([5, 4], [1, 2], [0, 1], [0, 0], swap_xy=True)
    np.testing.assert_array_equal(swapped.x, [1, 2])
    np.testing.assert_array_equal(swapped.y, [5, 4])


def test_constructor_validates_structured_arrays():
    ev = np.zeros(2, dtype=EVENT_DTYPE)
    ev["t"] = [5, 3]
    with pytest.raises(EventFormatError, match="decreases at index 1"):
        EventStream(ev, 8, 6)
    with pytest.raises(EventFormatError, match="dtype"):
        EventStream(np.zeros(2, dtype=np.int64), 8, 6)
    ev["t"] = [3, 5]
    s = EventStream.from_structured(ev, 8, 6)
    ev["x"] = 7
    assert s.x.tolist() == [0, 0]  # from_structured copies


def test_window_is_half_open_and_a_view():
    s = make(np.zeros(6), np.zeros(6), [0, 10, 10, 20, 30, 40], np.zeros(6))
    w = s.window(10, 30)
    np.testing.assert_array_equal(w.t, [10, 10, 20])
    assert np.shares_memory(w.events, s.events)
    assert len(s.window(41, 100)) == 0
    with pytest.raises(EventFormatError, match="before its start"):
        s.window(30, 10)


def test_bins_end_at_times():
    s = make(np.zeros(6), np.zeros(6), [0, 10, 10, 20, 30, 40], np.zeros(6))
    np.testing.assert_array_equal(s.bin_bounds([20, 40, 100], 20), [[0, 3], [3, 5], [6, 6]])
    bins = s.bins([20, 41], 20)
    assert [b.t.tolist() for b in bins] == [[0, 10, 10], [30, 40]]
    with pytest.raises(EventFormatError, match="window_us"):
        s.bin_bounds([10], 0)


def test_concatenate_merges_stably():
    a = make([1, 2], [0, 0], [0, 10], [1, 1])
    b = make([3, 4], [0, 0], [5, 10], [0, 0])
    m = EventStream.concatenate([a, b])
    np.testing.assert_array_equal(m.t, [0, 5, 10, 10])
    np.testing.assert_array_equal(m.x, [1, 3, 2, 4])  # equal t: order of streams kept
    with pytest.raises(EventFormatError, match="sensor"):
        EventStream.concatenate([a, make([1], [1], [1], [1], width=20)])


def test_polarity_and_roi_filters():
    s = make([0, 3, 5, 7], [0, 2, 3, 5], [0, 1, 2, 3], [0, 1, 0, 1])
    assert s.select_polarity(1).x.tolist() == [3, 7]
    roi = s.crop(2, 1, 4, 3)
    assert roi.x.tolist() == [3, 5] and roi.width == 8
    rec = s.crop(2, 1, 4, 3, recentre=True)
    assert rec.x.tolist() == [1, 3] and rec.y.tolist() == [1, 2] and rec.shape == (3, 4)
    with pytest.raises(EventFormatError, match="ROI"):
        s.crop(6, 0, 4, 2)


def test_indexing_keeps_order():
    s = make([0, 1, 2, 3], [0, 0, 0, 0], [0, 1, 2, 3], [0, 1, 0, 1])
    assert s[1:3].t.tolist() == [1, 2]
    assert s[np.array([0, 2])].t.tolist() == [0, 2]
    with pytest.raises(EventFormatError, match="non-decreasing"):
        s[np.array([2, 0])]
    with pytest.raises(EventFormatError, match="step 1"):
        s[::-1]


def test_shift_time_copies():
    s = make([0], [0], [5], [1])
    assert s.shift_time(10).t.tolist() == [15] and s.t.tolist() == [5]


events_strategy = st.integers(min_value=0, max_value=60).flatmap(
    lambda n: st.tuples(
        st.lists(st.integers(0, 345), min_size=n, max_size=n),
        st.lists(st.integers(0, 259), min_size=n, max_size=n),
        st.lists(st.integers(0, 10**9), min_size=n, max_size=n),
        st.lists(st.booleans(), min_size=n, max_size=n),
    )
)


@settings(max_examples=60, deadline=None)
@given(events_strategy)
def test_property_converters_round_trip(ev):
    x, y, t, on = ev
    t = np.sort(np.array(t, dtype=np.int64))
    on = np.array(on, dtype=bool)
    base = make(x, y, t, on.astype(np.uint8), width=346, height=260)
    # seconds as float64, ±1 polarity and bool polarity all give the same stream
    pm1 = np.where(on, 1, -1)
    for kw in (dict(t=t / 1e6, t_unit="s", p=pm1, polarity="pm1"),
               dict(t=t.astype(np.float64), p=on, polarity="bool"),
               dict(t=(t - t.min(initial=0)).astype(np.uint32), t_offset_us=int(t.min(initial=0)), p=on)):
        other = EventStream.from_arrays(x=np.array(x, dtype=np.int64), y=np.array(y, dtype=np.int64),
                                        width=346, height=260, **kw)
        assert other.equals(base)


@settings(max_examples=60, deadline=None)
@given(events_strategy, st.integers(0, 10**9), st.integers(1, 10**9))
def test_property_window_matches_mask(ev, start, length):
    x, y, t, on = ev
    s = make(x, y, np.sort(np.array(t, dtype=np.int64)), np.array(on, dtype=np.uint8), width=346, height=260)
    w = s.window(start, start + length)
    mask = (s.t >= start) & (s.t < start + length)
    assert w.equals(s[mask])
    (a, b), = s.bin_bounds([start + length], length)
    assert s[int(a):int(b)].equals(w)
