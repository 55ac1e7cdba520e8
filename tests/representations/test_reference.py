"""Numba kernels against the plain-NumPy references of ``_reference.py``.

Counts, marks, timestamps and stacks must be bit-exact; float outputs within
1e-6. Each case runs on one thread (one bin per task) and on two threads, where
few large bins are split into event chunks reduced afterwards.
"""

import numba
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
from hybridstereo.representations import _reference as ref

W, H = 37, 23
THREADS = sorted({1, min(2, numba.config.NUMBA_NUM_THREADS)})


def random_stream(n, seed, t_max=100_000):
    rng = np.random.default_rng(seed)
    t = np.sort(rng.integers(0, t_max, n))
    # repeated timestamps and exact bin-edge times
    t[: n // 10] = 20_000
    t = np.sort(t)
    return EventStream.from_arrays(
        x=rng.integers(0, W, n), y=rng.integers(0, H, n), t=t,
        p=rng.integers(0, 2, n).astype(np.uint8), width=W, height=H,
    )


# bin ends include an empty bin (before any event), edges exactly at event times, past the end
TIMES = np.array([-500, 0, 20_000, 20_001, 55_555, 100_000, 250_000])
WINDOW = 20_000


@pytest.fixture(params=THREADS, ids=lambda n: f"threads{n}")
def threads(request):
    before = numba.get_num_threads()
    numba.set_num_threads(request.param)
    yield request.param
    numba.set_num_threads(before)


@pytest.fixture(scope="module", params=[(3_000, 1), (80_000, 2)], ids=["small", "chunked"])
def case(request):
    """(stream, unbatched bins, batched bins); 80k events exceed the chunking threshold."""
    n, seed = request.param
    s = random_stream(n, seed)
    whole = dict(bounds=np.array([[0, n]]), starts=np.array([s.t[0]]),
                 windows=np.array([s.t[-1] - s.t[0] + 1]))
    whole["ends"] = whole["starts"] + whole["windows"]
    bb = s.bin_bounds(TIMES, WINDOW)
    batched = dict(bounds=bb, starts=TIMES - WINDOW, windows=np.full(TIMES.size, WINDOW), ends=TIMES)
    return s, whole, batched


def both(case):
    s, whole, batched = case
    yield {}, whole, (lambda a: a[0])
    yield {"times_us": TIMES, "window_us": WINDOW}, batched, (lambda a: a)


def test_count_and_binary_bit_exact(case, threads):
    s = case[0]
    for kw, b, sq in both(case):
        np.testing.assert_array_equal(count_image(s, **kw), sq(ref.count_image(s.events, b["bounds"], H, W)))
        np.testing.assert_array_equal(binary_image(s, **kw), sq(ref.binary_image(s.events, b["bounds"], H, W)))


@pytest.mark.parametrize("normalize", [True, False])
def test_paper_image_bit_exact(case, threads, normalize):
    s = case[0]
    for kw, b, sq in both(case):
        expected = ref.paper_image(s.events, b["bounds"], H, W, IMAGENET_MEAN, IMAGENET_STD, normalize)
        np.testing.assert_array_equal(paper_image(s, normalize=normalize, **kw), sq(expected))


@pytest.mark.parametrize("num_bins, signed", [(5, True), (1, True), (9, False)])
def test_voxel_grid_within_1e6(case, threads, num_bins, signed):
    s = case[0]
    for kw, b, sq in both(case):
        got = voxel_grid(s, num_bins=num_bins, signed=signed, **kw)
        expected = ref.voxel_grid(s.events, b["bounds"], b["starts"], b["windows"], H, W, num_bins, signed)
        np.testing.assert_allclose(got, sq(expected), rtol=1e-6, atol=1e-6)


def test_surfaces_match(case, threads):
    s = case[0]
    for kw, b, sq in both(case):
        np.testing.assert_array_equal(
            surface_of_active_events(s, **kw), sq(ref.surface_of_active_events(s.events, b["bounds"], H, W)))
        got = time_surface(s, tau_us=5_000.0, **kw)
        expected = ref.time_surface(s.events, b["bounds"], b["ends"], 5_000.0, H, W)
        np.testing.assert_allclose(got, sq(expected), rtol=1e-6, atol=1e-6)


@pytest.mark.parametrize("num_stacks", [1, 5])
def test_event_stack_bit_exact(case, threads, num_stacks):
    s = case[0]
    for kw, b, sq in both(case):
        expected = ref.event_stack(s.events, b["bounds"], H, W, num_stacks)
        np.testing.assert_array_equal(event_stack(s, num_stacks=num_stacks, **kw), sq(expected))


def test_batched_equals_per_bin_calls():
    s = random_stream(2_000, 7)
    batched = voxel_grid(s, times_us=TIMES, window_us=WINDOW)
    for k, t in enumerate(TIMES):
        np.testing.assert_array_equal(batched[k], voxel_grid(s, times_us=[t], window_us=WINDOW)[0])
    counts = count_image(s, times_us=TIMES, window_us=WINDOW)
    for k, window in enumerate(s.bins(TIMES, WINDOW)):
        np.testing.assert_array_equal(counts[k], count_image(window))
