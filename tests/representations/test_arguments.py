"""Bad arguments raise typed errors; inputs are never modified."""

import numpy as np
import pytest

from hybridstereo import EventFormatError
from hybridstereo._errors import ShapeError
from hybridstereo.events import EventStream
from hybridstereo.representations import (
    RepresentationError,
    binary_image,
    count_image,
    event_stack,
    normalize_to_uint8,
    paper_image,
    surface_of_active_events,
    time_surface,
    to_single_channel,
    voxel_grid,
)

W, H = 8, 6


@pytest.fixture
def fields():
    rng = np.random.default_rng(3)
    n = 200
    return dict(x=rng.integers(0, W, n).astype(np.uint16), y=rng.integers(0, H, n).astype(np.uint16),
                t=np.sort(rng.integers(0, 1000, n)).astype(np.int64),
                p=rng.integers(0, 2, n).astype(np.uint8))  # the real dtype: uint8 polarity


@pytest.fixture
def s(fields):
    return EventStream.from_arrays(**fields, width=W, height=H)


ALL = [
    (count_image, {}), (binary_image, {}), (paper_image, {}), (voxel_grid, {}),
    (time_surface, {"tau_us": 100.0}), (surface_of_active_events, {}), (event_stack, {}),
]


@pytest.mark.parametrize("func, kwargs", ALL, ids=lambda v: getattr(v, "__name__", ""))
def test_inputs_unchanged(fields, func, kwargs):
    snapshot = {k: v.copy() for k, v in fields.items()}
    stream = EventStream.from_arrays(**fields, width=W, height=H)
    events_before = stream.events.copy()
    func(stream, **kwargs)
    func(stream, times_us=[500, 1000], window_us=400, **kwargs)
    for k in fields:
        np.testing.assert_array_equal(fields[k], snapshot[k])
    np.testing.assert_array_equal(stream.events, events_before)


def test_voxel_grid_keeps_off_events_negative(s):
    # the tonic bug: with a uint8/bool polarity an OFF event must still count -1
    off = s.select_polarity(0)
    assert voxel_grid(off, num_bins=1).min() < 0 and voxel_grid(off, num_bins=1).max() == 0


@pytest.mark.parametrize("func, kwargs", ALL, ids=lambda v: getattr(v, "__name__", ""))
def test_not_a_stream(func, kwargs):
    with pytest.raises(RepresentationError, match="EventStream"):
        func(np.zeros(3), **kwargs)


@pytest.mark.parametrize("kw, match", [
    ({"times_us": [100]}, "window_us: required"),
    ({"window_us": 100}, "without times_us"),
    ({"times_us": [100], "window_us": 0}, "window_us"),
    ({"times_us": [100], "window_us": 1.5}, "window_us"),
    ({"times_us": [[100]], "window_us": 10}, "times_us"),
    ({"times_us": [100.5], "window_us": 10}, "times_us"),
])
def test_bad_bins(s, kw, match):
    with pytest.raises(RepresentationError, match=match):
        count_image(s, **kw)


def test_representation_error_is_typed():
    assert issubclass(RepresentationError, EventFormatError) and issubclass(RepresentationError, ValueError)


@pytest.mark.parametrize("call, match", [
    (lambda s: voxel_grid(s, num_bins=0), "num_bins"),
    (lambda s: voxel_grid(s, num_bins=2.0), "num_bins"),
    (lambda s: voxel_grid(s, signed=1), "signed"),
    (lambda s: paper_image(s, normalize="yes"), "normalize"),
    (lambda s: time_surface(s, tau_us=0), "tau_us"),
    (lambda s: time_surface(s, tau_us=float("nan")), "tau_us"),
    (lambda s: time_surface(s, tau_us=10, t_ref_us=5), "before the stream's last event"),
    (lambda s: time_surface(s, tau_us=10, t_ref_us=5000, times_us=[10], window_us=5), "not allowed"),
    (lambda s: event_stack(s, num_stacks=0), "num_stacks"),
    (lambda s: event_stack(s, num_stacks=33), "num_stacks"),
    (lambda s: event_stack(s, num_events=0), "num_events"),
])
def test_bad_settings(s, call, match):
    with pytest.raises(RepresentationError, match=match):
        call(s)


def test_to_single_channel_modes():
    rep = np.array([[[1.0, 0.0]], [[2.0, -3.0]]])  # [C=2, H=1, W=2]
    # the channel axis stays (C = 1): [C, H, W] -> [1, H, W], [N, C, H, W] -> [N, 1, H, W]
    np.testing.assert_array_equal(to_single_channel(rep), [[[3.0, -3.0]]])
    np.testing.assert_array_equal(to_single_channel(rep, mode="abs_sum"), [[[3.0, 3.0]]])
    np.testing.assert_array_equal(to_single_channel(rep, mode="on_minus_off"), [[[1.0, -3.0]]])
    np.testing.assert_array_equal(to_single_channel(rep, mode="max"), [[[2.0, 0.0]]])
    np.testing.assert_array_equal(to_single_channel(rep, mode="mean"), [[[1.5, -1.5]]])
    batch = np.stack([rep, 2 * rep])
    out = to_single_channel(batch, mode="on_minus_off")
    assert out.shape == (2, 1, 1, 2) and out.dtype == np.float32
    np.testing.assert_array_equal(out[1], [[[2.0, -6.0]]])
    before = rep.copy()
    to_single_channel(rep)
    np.testing.assert_array_equal(rep, before)


def test_to_single_channel_errors():
    with pytest.raises(ShapeError, match="rep"):
        to_single_channel(np.zeros((4, 4)))
    with pytest.raises(ShapeError, match="2 channels"):
        to_single_channel(np.zeros((3, 4, 4)), mode="on_minus_off")
    with pytest.raises(RepresentationError, match="mode"):
        to_single_channel(np.zeros((2, 4, 4)), mode="median")


def test_normalize_to_uint8():
    img = np.array([[0.0, 1.0, 2.0, 4.0, 100.0]])
    out = normalize_to_uint8(img, clip_percentile=100)
    np.testing.assert_array_equal(out, [[0, 3, 5, 10, 255]])
    # percentile over non-zero pixels: the 75th of |1, 2, 4, 100| is 28 -> 100 clipped to 255
    np.testing.assert_array_equal(normalize_to_uint8(img, clip_percentile=75)[0, [0, 4]], [0, 255])
    signed = normalize_to_uint8(np.array([[-2.0, 0.0, 2.0, np.nan]]), clip_percentile=100)
    np.testing.assert_array_equal(signed, [[0, 128, 255, 0]])
    assert normalize_to_uint8(np.zeros((2, 3, 3))).shape == (2, 3, 3)
    batch = normalize_to_uint8(np.stack([img, 2 * img])[:, None], clip_percentile=100)  # [N, 1, H, W], per frame
    assert batch.shape == (2, 1, 1, 5)
    np.testing.assert_array_equal(batch[1, 0], [[0, 3, 5, 10, 255]])
    assert not normalize_to_uint8(np.zeros((3, 3))).any()
    with pytest.raises(ShapeError):
        normalize_to_uint8(np.zeros(5))
    with pytest.raises(RepresentationError, match="clip_percentile"):
        normalize_to_uint8(img, clip_percentile=0)
