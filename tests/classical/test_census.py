"""Census SGM matcher: kernels against the NumPy references, known answers, input checks."""

import contextlib

import numpy as np
import pytest

import hybridstereo
from hybridstereo import ShapeError
from hybridstereo.classical import (CensusMatcher, CensusSettings, ClassicalError, census_sgm, census_transform,
                                    hamming_cost_volume)
from hybridstereo.classical import _kernels as K
from hybridstereo.classical import _reference as ref
from hybridstereo.classical._census import WINDOWS


def _texture(rng, shape, levels=255):
    return (rng.random(shape) * levels).astype(np.uint8)


@contextlib.contextmanager
def _numba_threads(threads):
    """Run the block with ``threads`` Numba threads (at most what the process has), then restore."""
    import numba

    old = numba.get_num_threads()
    numba.set_num_threads(min(threads, numba.config.NUMBA_NUM_THREADS))
    try:
        yield
    finally:
        numba.set_num_threads(old)


@pytest.mark.parametrize("window", sorted(WINDOWS))
@pytest.mark.parametrize("reference", ["mean", "center"])
def test_census_matches_reference(rng, window, reference):
    img = _texture(rng, (17, 23), levels=6)  # few levels: many ties exercise the strict comparison
    win_h, win_w = WINDOWS[window]
    expected = ref.census_reference(img, win_h, win_w, reference == "mean")
    np.testing.assert_array_equal(census_transform(img, window=window, reference=reference), expected)


def test_census_flat_image_is_zero():
    assert not census_transform(np.full((9, 11), 7, np.uint8)).any()


def test_cost_volume_matches_reference(rng):
    cl = rng.integers(0, 2**62, (6, 30), dtype=np.uint64)
    cr = rng.integers(0, 2**62, (6, 30), dtype=np.uint64)
    np.testing.assert_array_equal(hamming_cost_volume(cl, cr, max_disp=12, n_bits=62),
                                  ref.cost_volume_reference(cl, cr, 12, 62))


_EIGHT_PATHS_SLOW = pytest.param(8, marks=pytest.mark.slow)  # 8-path kernels: ~1 min of cold Numba compile


@pytest.mark.parametrize("paths", [3, 4, _EIGHT_PATHS_SLOW])
@pytest.mark.parametrize("p2_gradient", [0.0, 8.0])
def test_aggregation_matches_reference(rng, paths, p2_gradient):
    s = CensusSettings(max_disp=9, window="5x5", paths=paths, P1=3, P2=40, p2_gradient=p2_gradient)
    left = _texture(rng, (11, 19))
    right = _texture(rng, (11, 19))
    m = CensusMatcher(s)
    agg = m.aggregate(left, right).copy()
    cl = ref.census_reference(left, 5, 5, True)
    cr = ref.census_reference(right, 5, 5, True)
    cost = ref.cost_volume_reference(cl, cr, 9, s.n_bits)
    expected = ref.aggregate_reference(cost, left, 3, s.p2_table(), paths)
    np.testing.assert_array_equal(agg.astype(np.int64), expected)


@pytest.mark.slow  # select_kernel serves the 8-path mode; the 4-path selection is checked by the pipeline test
@pytest.mark.parametrize("lr", [-1, 0, 1])
def test_selection_matches_reference(rng, lr):
    agg = rng.integers(0, 60, (5, 21, 10)).astype(np.uint16)
    agg[:, :, 4] = rng.integers(0, 5, (5, 21))  # a clear winner at d = 4 for most pixels
    disp = np.empty((5, 21), np.float32)
    conf = np.empty((5, 21), np.float32)
    best = np.empty((5, 21), np.int16)
    keys = np.empty((1, 5, 21), np.uint32)
    K.select_kernel(agg, 0.1, True, disp, conf, best, keys)
    if lr >= 0:
        K.lr_check_kernel(disp, conf, best, keys, lr)
    d_ref, c_ref = ref.select_reference(agg, 10, 0.1, lr, True)
    np.testing.assert_array_equal(np.isnan(disp), np.isnan(d_ref))
    np.testing.assert_allclose(disp, d_ref, rtol=0, atol=1e-5)
    np.testing.assert_allclose(conf, c_ref, rtol=0, atol=1e-6)
    assert np.isfinite(disp).any() and np.isnan(disp).any()


@pytest.mark.parametrize("paths", [3, 4, _EIGHT_PATHS_SLOW])
@pytest.mark.parametrize("threads", [1, 2])
def test_full_matcher_matches_reference_pipeline(rng, paths, threads):
    s = CensusSettings(max_disp=12, window="7x7", paths=paths, P1=4, P2=50, p2_gradient=10.0, uniqueness=0.05,
                       lr_max_diff=1, speckle_window=0, min_texture_bits=0)
    left = _texture(rng, (14, 33))
    right = np.roll(left, -3, axis=1)
    right[:, -3:] = _texture(rng, (14, 3))
    with _numba_threads(threads):
        d, c = CensusMatcher(s).compute(left, right, return_confidence=True)
    cost = ref.cost_volume_reference(ref.census_reference(left, 7, 7, True), ref.census_reference(right, 7, 7, True),
                                     12, s.n_bits)
    agg = ref.aggregate_reference(cost, left, 4, s.p2_table(), paths)
    d_ref, c_ref = ref.select_reference(agg, 12, 0.05, 1, True)
    np.testing.assert_array_equal(np.isnan(d), np.isnan(d_ref))
    np.testing.assert_allclose(d, d_ref, atol=1e-5)
    np.testing.assert_allclose(c, c_ref, atol=1e-6)


@pytest.mark.parametrize("levels, max_size", [(4, 6), (2, 40), (2, 400)])  # 2 levels: regions across the seam
@pytest.mark.parametrize("threads", [1, 2])
def test_speckle_matches_reference(rng, levels, max_size, threads):
    disp = rng.integers(0, levels, (21, 25)).astype(np.float32)
    disp[rng.random((21, 25)) < 0.2] = np.nan
    expected = ref.speckle_reference(disp, max_size, 0.0)
    out = disp.copy()
    conf = np.ones_like(disp)
    with _numba_threads(threads):
        removed = K.speckle_kernel(out, conf, max_size, np.float32(0.0), np.empty(525, np.int32),
                                   np.empty(525, np.int32))
    np.testing.assert_array_equal(out, expected)
    assert removed == np.isnan(expected).sum() - np.isnan(disp).sum() > 0
    np.testing.assert_array_equal(conf == 0, np.isnan(expected) & ~np.isnan(disp))  # conf cleared where removed


def test_known_shift_is_recovered(rng):
    left = _texture(rng, (40, 90))
    right = np.roll(left, -7, axis=1)  # right pixel x - 7 sees left pixel x
    d, c = census_sgm(left, right, max_disp=24, return_confidence=True)
    inner = d[:, 30:85]
    assert np.isfinite(inner).mean() > 0.95
    err = np.abs(inner[np.isfinite(inner)] - 7.0)
    assert err.max() < 0.2 and err.mean() < 0.02  # integer shift: parabola refinement stays near 7
    assert ((c >= 0) & (c <= 1)).all() and (c[np.isnan(d)] == 0).all()


@pytest.mark.parametrize("paths", [3, 4])
def test_slanted_plane_events_davis_size(slanted_pair, paths):
    from hybridstereo import representations as rep

    left, right, gt = slanted_pair
    truth = hybridstereo.synthetic.slanted_plane_disparity()
    d = hybridstereo.census_sgm(left, right, times_us=[50_000], window_us=50_000, max_disp=64, paths=paths)
    assert d.shape == (1, 260, 346) and d.dtype == np.float32
    ok = np.isfinite(d[0])
    assert ok.mean() > 0.85
    assert np.abs(d[0][ok] - truth[ok]).mean() < 0.5
    img = rep.to_single_channel(rep.count_image(left), mode="sum")
    d2 = census_sgm(img, rep.to_single_channel(rep.count_image(right), mode="sum"), max_disp=64, paths=paths)
    np.testing.assert_array_equal(d2, d[0])  # float bins go through the same normalisation


def test_batch_and_no_mutation(rng):
    left = _texture(rng, (3, 20, 40))
    right = np.roll(left, -3, axis=2)
    before = left.copy(), right.copy()
    d = census_sgm(left[:, None], right[:, None], max_disp=8)  # a batch is [N, 1, H, W]
    assert d.shape == (3, 20, 40)
    np.testing.assert_array_equal(d[1], census_sgm(left[1], right[1], max_disp=8))
    np.testing.assert_array_equal(left, before[0])
    np.testing.assert_array_equal(right, before[1])


def test_matcher_reuses_buffers_and_changes_shape(rng):
    m = CensusMatcher(CensusSettings(max_disp=8))
    a, b = _texture(rng, (20, 30)), _texture(rng, (20, 30))
    first = m.compute(a, b)
    m.compute(_texture(rng, (12, 16)), _texture(rng, (12, 16)))
    np.testing.assert_array_equal(m.compute(a, b), first)


def test_flat_images_give_no_answer():
    flat = np.full((20, 40), 50, np.uint8)
    assert np.isnan(census_sgm(flat, flat, max_disp=8)).all()


@pytest.mark.parametrize("kwargs", [dict(max_disp=1), dict(window="3x3"), dict(paths=6), dict(P2=3, P1=5),
                                    dict(uniqueness=1.0), dict(lr_max_diff=-2), dict(subpixel=1),
                                    dict(speckle_range=-1.0), dict(P2=5000)])
def test_settings_are_validated(kwargs):
    with pytest.raises(ClassicalError):
        CensusSettings(**kwargs)


def test_bad_inputs():
    with pytest.raises(ShapeError, match="right_bins"):
        census_sgm(np.zeros((10, 20)), np.zeros((10, 21)))
    with pytest.raises(ShapeError, match="left_bins"):
        census_sgm(np.zeros((2, 3, 10, 20)), np.zeros((2, 3, 10, 20)))
    with pytest.raises(ShapeError, match="NaN"):
        census_sgm(np.full((10, 20), np.nan), np.zeros((10, 20)))
    with pytest.raises(ShapeError, match="compute\\(\\) matches one pair"):
        CensusMatcher().compute(np.zeros((2, 1, 10, 20)), np.zeros((2, 1, 10, 20)))
    with pytest.raises(ShapeError, match="times_us"):
        census_sgm(np.zeros((10, 20)), np.zeros((10, 20)), times_us=[1], window_us=1)


@pytest.mark.parametrize("representation", ["time_surface", "binary"])
def test_time_surface_and_binary_bins(slanted_pair, representation):
    left, right, _ = slanted_pair
    truth = hybridstereo.synthetic.slanted_plane_disparity()
    d = census_sgm(left, right, times_us=50_000, window_us=20_000, max_disp=64, representation=representation)
    ok = np.isfinite(d)
    assert d.shape == (260, 346) and ok.mean() > 0.5
    assert np.abs(d[ok] - truth[ok]).mean() < 0.5


@pytest.mark.parametrize("paths", [3, 4])
@pytest.mark.parametrize("max_disp, p2_gradient", [(20, 0.0), (32, 6.0)])
def test_matcher_matches_reference_for_other_d(rng, paths, max_disp, p2_gradient):
    # the 3- and 4-path kernels are compiled per D (unrolled d loops): check D with and without a remainder
    # of 16, constant P2 (one-entry table) and the edge-aware table, texture check on
    s = CensusSettings(max_disp=max_disp, window="5x5", paths=paths, P1=3, P2=30, p2_gradient=p2_gradient,
                       uniqueness=0.1, lr_max_diff=0, speckle_window=0, min_texture_bits=3)
    left = _texture(rng, (9, 2 * max_disp + 7))
    right = np.roll(left, -5, axis=1)
    right[:, -5:] = _texture(rng, (9, 5))
    left[:3, :6] = 100  # a flat corner: texture check
    d, c = CensusMatcher(s).compute(left, right, return_confidence=True)
    cl = ref.census_reference(left, 5, 5, True)
    cost = ref.cost_volume_reference(cl, ref.census_reference(right, 5, 5, True), max_disp, s.n_bits)
    agg = ref.aggregate_reference(cost, left, 3, s.p2_table(), paths)
    d_ref, c_ref = ref.select_reference(agg, max_disp, 0.1, 0, True)
    flat = np.bitwise_count(cl) < 3
    d_ref[flat] = np.nan
    c_ref[flat] = 0.0
    np.testing.assert_array_equal(np.isnan(d), np.isnan(d_ref))
    np.testing.assert_allclose(d, d_ref, atol=1e-5)
    np.testing.assert_allclose(c, c_ref, atol=1e-6)
    assert np.isfinite(d).mean() > 0.3 and np.isnan(d).any()


@pytest.mark.parametrize("threads", [1, 2])
@pytest.mark.parametrize("height", [23, 24])  # odd: the two parts differ by a row
def test_fused_three_path_matcher_with_speckle_matches_reference(rng, threads, height):
    # census, SGM, selection and speckle run in one parallel region: compare with the reference chain
    s = CensusSettings(max_disp=12, window="7x7", paths=3, P1=4, P2=40, uniqueness=0.05, lr_max_diff=1,
                       speckle_window=12, speckle_range=0.05, min_texture_bits=2)
    left = _texture(rng, (height, 37), levels=4)  # few levels: flat windows, ties and small regions
    right = np.roll(left, -2, axis=1)
    with _numba_threads(threads):
        d, c = CensusMatcher(s).compute(left, right, return_confidence=True)
    cl = ref.census_reference(left, 7, 7, True)
    cost = ref.cost_volume_reference(cl, ref.census_reference(right, 7, 7, True), 12, s.n_bits)
    d_ref, c_ref = ref.select_reference(ref.aggregate_reference(cost, left, 4, s.p2_table(), 3), 12, 0.05, 1, True)
    flat = np.bitwise_count(cl) < 2
    d_ref[flat] = np.nan
    before = np.isfinite(d_ref).sum()
    d_ref = ref.speckle_reference(d_ref, 12, 0.05)  # sub-pixel steps split regions
    c_ref[np.isnan(d_ref)] = 0.0
    assert 0 < np.isfinite(d_ref).sum() < before  # the filter removed something and kept something
    np.testing.assert_array_equal(np.isnan(d), np.isnan(d_ref))
    np.testing.assert_allclose(d, d_ref, atol=1e-5)
    np.testing.assert_allclose(c, c_ref, atol=1e-6)


@pytest.mark.parametrize("shape", [(1, 40), (2, 40), (3, 5), (60, 9)])
def test_speckle_matches_reference_on_thin_images(rng, shape):
    # one row (a single part, no seam), two rows (a seam and nothing else), tall and narrow (long regions
    # crossing the seam)
    disp = rng.integers(0, 3, shape).astype(np.float32)
    disp[rng.random(shape) < 0.15] = np.nan
    expected = ref.speckle_reference(disp, 6, 0.0)
    out = disp.copy()
    n = shape[0] * shape[1]
    removed = K.speckle_kernel(out, np.ones_like(disp), 6, np.float32(0.0), np.empty(n, np.int32),
                               np.empty(n, np.int32))
    np.testing.assert_array_equal(out, expected)
    assert removed == np.isnan(expected).sum() - np.isnan(disp).sum()


def test_census_sgm_reuses_matchers_safely(rng):
    # census_sgm keeps per-thread matchers: interleaved settings and shapes, and two threads at once,
    # must give what fresh matchers give
    import threading
    from concurrent.futures import ThreadPoolExecutor

    import numba

    from hybridstereo.classical._census import _cached_matcher

    pairs = [(_texture(rng, shape), _texture(rng, shape)) for shape in ((20, 40), (24, 50), (20, 40))]
    pairs = [(a, np.roll(a, -4, axis=1)) for a, _ in pairs]
    kwargs = [dict(max_disp=12), dict(max_disp=12, paths=3), dict(max_disp=8, uniqueness=0.1)]
    expected = [[CensusMatcher(CensusSettings(**kw)).compute(a, b) for a, b in pairs] for kw in kwargs]
    for _ in range(2):
        for i, (a, b) in enumerate(pairs):
            for k, kw in enumerate(kwargs):
                np.testing.assert_array_equal(census_sgm(a, b, **kw), expected[k][i])

    settings = CensusSettings(max_disp=12)
    other = []
    worker = threading.Thread(target=lambda: other.append(_cached_matcher(settings)))
    worker.start()
    worker.join()
    assert other[0] is not _cached_matcher(settings) and _cached_matcher(settings) is _cached_matcher(settings)

    # Numba's workqueue layer aborts on parallel launches from two threads at once (omp and tbb do not):
    # there the two workers take turns per call, which still interleaves their cached matchers
    turns = threading.Lock() if numba.threading_layer() not in ("omp", "tbb") else None

    def run(k):
        out = []
        for a, b in pairs * 3:
            if turns is None:
                out.append(census_sgm(a, b, **kwargs[k]))
            else:
                with turns:
                    out.append(census_sgm(a, b, **kwargs[k]))
        return out

    with ThreadPoolExecutor(2) as pool:
        results = list(pool.map(run, [0, 1, 0, 1]))
    for k, result in zip([0, 1, 0, 1], results):
        for got, want in zip(result, expected[k] * 3):
            np.testing.assert_array_equal(got, want)


@pytest.mark.parametrize("paths", [3, 4])
@pytest.mark.parametrize("shape, max_disp", [((3, 3), 8), ((4, 9), 12), ((5, 30), 20)])  # D may exceed W; D values
# that other tests compile too (each D is a compiled kernel of its own)
def test_tiny_images_match_reference(rng, paths, shape, max_disp):
    s = CensusSettings(max_disp=max_disp, window="5x5", paths=paths, P1=3, P2=30, uniqueness=0.0, lr_max_diff=1,
                       speckle_window=0, min_texture_bits=0)
    left, right = _texture(rng, shape), _texture(rng, shape)
    d, c = CensusMatcher(s).compute(left, right, return_confidence=True)
    cost = ref.cost_volume_reference(ref.census_reference(left, 5, 5, True), ref.census_reference(right, 5, 5, True),
                                     max_disp, s.n_bits)
    d_ref, c_ref = ref.select_reference(ref.aggregate_reference(cost, left, 3, s.p2_table(), paths), max_disp, 0.0,
                                        1, True)
    np.testing.assert_array_equal(np.isnan(d), np.isnan(d_ref))
    np.testing.assert_allclose(d, d_ref, atol=1e-5)
    np.testing.assert_allclose(c, c_ref, atol=1e-6)
