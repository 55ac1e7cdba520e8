"""Projector demodulation: frequency/phase estimates, clock offset, pattern image, pattern-aware matching."""

import numpy as np
import pytest

from hybridstereo import EventFormatError, EventStream
from hybridstereo.classical import (ClassicalError, choose_sharpness, clock_offset_us, estimate_modulation, lock_in,
                                    pattern_evidence, pattern_image, pattern_sgm)
from hybridstereo.classical import _kernels as K
from hybridstereo.classical import _reference as ref
from hybridstereo.classical._pattern import _edge_phase
from hybridstereo.synthetic import blinking_dot_pair, slanted_plane_disparity


@pytest.fixture(scope="module")
def small_pair():
    """Blinking dots at 73 Hz (square wave), 60x120 px, 300 ms, with background noise."""
    disp = slanted_plane_disparity(60, 120, d0=8.0, dx=0.02, dy=0.02)
    left, right, gt = blinking_dot_pair(disp, duration_us=300_000, f_mod_hz=73.0, noise_hz=30.0, rng=7)
    return left, right, disp


def _rising_phase(f_hz):
    # blinking_dot_pair puts the first (rising) edge at a quarter period
    return 2 * np.pi * f_hz * (1e6 / (2 * f_hz) / 2) * 1e-6


def test_lock_in_matches_reference(small_pair):
    left = small_pair[0]
    z = lock_in(left, 73.0)
    z_ref = ref.lock_in_reference(left.t, left.p, 73.0)
    assert abs(z - z_ref) < 1e-6 * abs(z_ref)


def test_lock_in_is_exact_for_unsorted_far_timestamps():
    # the kernel's phase table is indexed from the earliest event: order and a large time base must not matter
    rng = np.random.default_rng(3)
    t = rng.integers(10**12, 10**12 + 2_000_000, 5_000)
    p = rng.integers(0, 2, t.size).astype(np.uint8)
    for f in (60.0, 73.0, 997.3):
        re, im = K.lock_in_kernel(t, p, 1e6 / f)
        z_ref = ref.lock_in_reference(t, p, f)
        assert abs(complex(re, -im) - z_ref) < 1e-9 * t.size  # relative to the largest possible |Z|


def test_lock_in_kernel_in_parallel_parts_is_bit_identical():
    rng = np.random.default_rng(6)
    t = np.sort(rng.integers(10**9, 10**9 + 2_000_000, 500_000))
    p = rng.integers(0, 2, t.size)
    for period in (1e6 / 60.0, 1e6 / 997.3):
        serial = K.lock_in_kernel(t, p, period, 1)
        for chunks in (2, 3, 8):
            assert K.lock_in_kernel(t, p, period, chunks) == serial
    shuffled = rng.permutation(t)  # unsorted: one part, the serial sums in the stream's order
    assert K.lock_in_kernel(shuffled, p, 1e6 / 60.0, 4) == K.lock_in_kernel(shuffled, p, 1e6 / 60.0, 1)


def test_edge_phase_histogram_counts_as_the_numpy_form(small_pair):
    left = small_pair[0]
    for f, phase in ((73.0, 0.3), (60.0, -2.0)):
        theta = np.mod(_edge_phase(left, f, phase), 2 * np.pi)
        expected = np.bincount(np.minimum((theta * (256 / (2 * np.pi))).astype(np.int64), 255), minlength=256)
        counts = K.edge_phase_histogram(left.t, left.p, 1e6 / f, phase, 256)
        np.testing.assert_array_equal(counts, expected)


def test_edge_phase_histogram_chunked_counts_equal_the_numpy_form():
    # 400 000 events in 1, 2 and 7 parallel parts
    rng = np.random.default_rng(5)
    n = 400_000
    stream = EventStream.from_arrays(x=rng.integers(0, 64, n), y=rng.integers(0, 48, n),
                                     t=np.sort(rng.integers(0, 2_000_000, n)), p=rng.integers(0, 2, n),
                                     width=64, height=48)
    theta = np.mod(_edge_phase(stream, 60.0, 0.7), 2 * np.pi)
    expected = np.bincount(np.minimum((theta * (256 / (2 * np.pi))).astype(np.int64), 255), minlength=256)
    for chunks in (1, 2, 7):
        np.testing.assert_array_equal(K.edge_phase_histogram(stream.t, stream.p, 1e6 / 60.0, 0.7, 256, chunks),
                                      expected)


def test_edge_phase_histogram_is_exact_on_long_clocks_and_at_period_boundaries():
    # timestamps up to ~11.6 days (1e12 µs), many on or next to multiples of the period, phases beyond ±π
    rng = np.random.default_rng(11)
    for f in (60.0, 59.94, 1000.0 / 3.0):
        period = 1e6 / f
        k = rng.integers(0, int(1e12 / period), 20_000)
        on_edges = np.round(k * period).astype(np.int64) + rng.integers(-1, 2, k.size)
        t = np.sort(np.concatenate([on_edges, rng.integers(0, 10**12, 20_000)]))
        p = rng.integers(0, 2, t.size)
        stream = EventStream.from_arrays(x=np.zeros(t.size, np.int64), y=np.zeros(t.size, np.int64), t=t, p=p,
                                         width=4, height=4)
        for phase in (0.0, 0.7, -3.0, 7.5):
            theta = np.mod(_edge_phase(stream, f, phase), 2 * np.pi)
            expected = np.bincount(np.minimum((theta * (256 / (2 * np.pi))).astype(np.int64), 255), minlength=256)
            np.testing.assert_array_equal(K.edge_phase_histogram(t, p, period, phase, 256, 2), expected)


def test_estimate_modulation_frequency_and_phase(small_pair):
    f, phase = estimate_modulation(small_pair[0])
    assert f == pytest.approx(73.0, abs=0.05)  # not an odd harmonic (219 Hz, 365 Hz …)
    assert abs(np.angle(np.exp(1j * (phase - _rising_phase(73.0))))) < 0.05
    f2, phase2 = estimate_modulation(small_pair[0], f_mod_hz=73.0)
    assert f2 == 73.0 and abs(np.angle(np.exp(1j * (phase2 - phase)))) < 0.01


@pytest.mark.parametrize("shift_us", [1234, -3000, 1_000_000 // 73 + 500])
def test_clock_offset(small_pair, shift_us):
    left, right, _ = small_pair
    period = 1e6 / 73.0
    expected = (shift_us + period / 2) % period - period / 2
    assert clock_offset_us(left, right.shift_time(shift_us), 73.0) == pytest.approx(expected, abs=20.0)


def test_pattern_image_keeps_dots_and_suppresses_random_phase_events(small_pair, rng):
    left = small_pair[0]
    h, w = left.shape
    # add scene-motion-like events at random times over the left half of the image
    n = 200_000
    motion = EventStream.from_arrays(x=rng.integers(0, w // 2, n), y=rng.integers(0, h, n),
                                     t=np.sort(rng.integers(0, 300_000, n)), p=rng.integers(0, 2, n),
                                     width=w, height=h)
    mixed = EventStream.concatenate([left, motion])
    img = pattern_image(mixed, 300_000, 100_000, f_mod=73.0)
    clean = pattern_image(left, 300_000, 100_000, f_mod=73.0)
    assert img.dtype == np.float32 and img.shape == (h, w) and (img >= 0).all()
    dots = clean > 0.5
    assert 0.1 < dots.mean() < 0.2  # dot density 0.15
    # the motion events multiply the raw counts in the left half but barely move the pattern image
    counts = np.bincount(mixed.window(200_000, 300_000).y.astype(int) * w + mixed.window(200_000, 300_000).x,
                         minlength=h * w).reshape(h, w)
    assert counts[:, : w // 2][~dots[:, : w // 2]].mean() > 5 * counts[:, w // 2:][~dots[:, w // 2:]].mean()
    assert np.median(img[:, : w // 2][dots[:, : w // 2]]) > 0.8
    assert np.mean(img[:, : w // 2][~dots[:, : w // 2]]) < 0.15


@pytest.mark.parametrize("jitter_us, noise_hz, expected", [(50.0, 400.0, (8.0, 16.0)), (2500.0, 0.0, (0.25, 0.5))])
def test_choose_sharpness_follows_the_phase_spread_and_the_clutter(jitter_us, noise_hz, expected):
    """Tightly locked dots among many random events want a sharp kernel; dots smeared over a wide
    phase range (2.5 ms at 73 Hz is ~1.1 rad) with nothing else firing want a broad one."""
    disp = np.full((40, 80), 6.0)
    left, _, gt = blinking_dot_pair(disp, duration_us=300_000, f_mod_hz=73.0, jitter_us=jitter_us,
                                    noise_hz=noise_hz, rng=3)
    f, phase = estimate_modulation(left, f_mod_hz=73.0)
    assert choose_sharpness(left, f, phase) in expected
    assert choose_sharpness(left, f, phase, candidates=[4.0]) == 4.0
    assert choose_sharpness(EventStream.empty(80, 40), f, phase) == 4.0
    # events at random phases only (no dots): nothing to fit, the default stays
    rng = np.random.default_rng(0)
    n = 50_000
    noise = EventStream.from_arrays(x=rng.integers(0, 80, n), y=rng.integers(0, 40, n),
                                    t=np.sort(rng.integers(0, 300_000, n)), p=rng.integers(0, 2, n),
                                    width=80, height=40)
    assert choose_sharpness(noise, f, phase) == 4.0
    # a few noise events (a dark static scene) score ~N(0, 1/N) and often pass the 0.1 floor by chance
    few = [EventStream.from_arrays(x=g.integers(0, 80, 60), y=g.integers(0, 40, 60),
                                   t=np.sort(g.integers(0, 300_000, 60)), p=g.integers(0, 2, 60), width=80, height=40)
           for g in (np.random.default_rng(seed) for seed in range(20))]
    assert all(choose_sharpness(ev, f, phase) == 4.0 for ev in few)
    # matched to the events, the automatic kernel scores the dots at least as well as a fixed one
    auto, fixed = (pattern_image(left, 300_000, 100_000, f, phase=phase, sharpness=k) for k in ("auto", 4.0))
    dots = np.isfinite(gt)
    assert auto[dots].mean() / max(auto[~dots].mean(), 1e-6) >= 0.9 * fixed[dots].mean() / max(fixed[~dots].mean(), 1e-6)


def test_pattern_sgm_known_answer_and_no_dots(small_pair, rng):
    left, right, disp = small_pair
    d, c = pattern_sgm(left, right, [200_000, 300_000], 100_000, max_disp=32, return_confidence=True)
    assert d.shape == (2, 60, 120)
    ok = np.isfinite(d)
    assert ok.mean() > 0.7
    assert np.abs(d[ok] - np.broadcast_to(disp, d.shape)[ok]).mean() < 0.5
    assert ((c >= 0) & (c <= 1)).all() and (c[~ok] == 0).all()
    # projector off, static scene: only noise at random phases → (almost) no answers
    n = 20_000
    noise = [EventStream.from_arrays(x=rng.integers(0, 120, n), y=rng.integers(0, 60, n),
                                     t=np.sort(rng.integers(0, 300_000, n)), p=rng.integers(0, 2, n),
                                     width=120, height=60) for _ in range(2)]
    d_off = pattern_sgm(noise[0], noise[1], 300_000, 100_000, f_mod=73.0, max_disp=32)
    assert np.isfinite(d_off).mean() < 0.01


def test_pattern_evidence_box_mean():
    p = np.zeros((20, 30), np.float32)
    p[10, 15] = 63.0
    ev = pattern_evidence(p, window=(7, 9))
    assert ev[10, 15] == pytest.approx(1.0)
    assert ev[10, 20] == 0 and ev[14, 15] == 0 and ev[13, 19] == pytest.approx(1.0)


def test_errors(small_pair):
    left = small_pair[0]
    with pytest.raises(EventFormatError, match="shorter"):
        estimate_modulation(left.window(0, 10_000))
    with pytest.raises(EventFormatError, match="EventStream"):
        estimate_modulation(np.zeros(3))
    with pytest.raises(ClassicalError, match="window_us"):
        pattern_image(left, 100_000, 0, f_mod=73.0)
    with pytest.raises(ClassicalError, match="f_mod_hz"):
        clock_offset_us(left, left, -1.0)
    with pytest.raises(ClassicalError, match="sharpness"):
        pattern_image(left, 100_000, 50_000, f_mod=73.0, sharpness="sharp")
    with pytest.raises(ClassicalError, match="candidates"):
        choose_sharpness(left, 73.0, 0.0, candidates=[])
    assert not pattern_image(EventStream.empty(120, 60), 100_000, 50_000).any()
