"""Event pixel physics: threshold counting on a log ramp, kernel = NumPy reference, noise, arbiter."""

import math

import numpy as np
import pytest

from hybridstereo.sim import EventCamera, EventCameraSettings, event_block_reference, shot_noise_rate_hz
from hybridstereo.sim._kernels import readout_kernel


def _ramp_steps(n_samples: int, t0: float, t1: float, total: float):
    """Steps over [0, total] whose geometry samples are [0, t0, ..., t1, total] (ramp between t0 and t1)."""
    times = np.concatenate([[0.0], np.linspace(t0, t1, n_samples), [total]])
    ta, tb = times[:-1], times[1:]
    j = ta.size
    return times, {"g": np.arange(j, dtype=np.int64), "fa": np.zeros(j), "fb": np.ones(j), "ma": np.zeros(j),
                   "mb": np.zeros(j), "aa": np.ones(j), "ab": np.ones(j), "ta": ta, "tb": tb}


def _ramp_irradiance(times, n_pix, l0, delta_l, t0, t1):
    frac = np.clip((times - t0) / (t1 - t0), 0, 1)
    L = l0 + delta_l * frac
    A = np.repeat(np.exp(L)[:, None], n_pix, axis=1).astype(np.float32)
    return A, np.zeros_like(A)


def _ramp_events(delta_l, *, sigma, n_pix=400, t0=0.1, t1=0.2):
    settings = EventCameraSettings(photoreceptor=False, leak_hz=0.0, shot_noise_hz=0.0, refractory_us=0.0,
                                   threshold_sigma=sigma, log_eps=1e-9)
    times, steps = _ramp_steps(200, t0, t1, 0.3)
    A, P = _ramp_irradiance(times, n_pix, math.log(0.5), delta_l, t0, t1)
    cam = EventCamera(settings, n_pix, seed=3, camera=0)
    cam.initialise(A[0])
    t, i, p = cam.pixel_events(A, P, steps)
    return settings, cam, t, i, p


@pytest.mark.parametrize("delta_l", [1.0, 2.37, -1.6])
def test_log_ramp_fires_floor_delta_over_c_inside_the_ramp(delta_l):
    settings, cam, t, i, p = _ramp_events(delta_l, sigma=0.0)
    counts = np.bincount(i, minlength=cam.n_pixels)
    expected = math.floor(abs(delta_l) / settings.contrast_threshold)
    assert np.all(np.abs(counts - expected) <= 1)
    assert np.all(p == (1 if delta_l > 0 else 0))
    assert t.min() >= 0.1 - 1e-12 and t.max() <= 0.2 + 1e-12
    # linear in log: successive events of a pixel are C / (ΔL / 0.1 s) apart
    gaps = np.diff(t)[np.diff(i) == 0]
    np.testing.assert_allclose(gaps, settings.contrast_threshold / abs(delta_l) * 0.1, rtol=2e-3)


def test_threshold_mismatch_spreads_counts_around_delta_over_c():
    settings, cam, t, i, p = _ramp_events(2.37, sigma=0.03)
    counts = np.bincount(i, minlength=cam.n_pixels)
    # L − ref starts uniform in (−C_off, C_on): on average half a threshold is used up by the OFF side
    assert abs(counts.mean() - (2.37 / 0.25 - 0.5)) < 0.25
    assert counts.std() > 0.3  # mismatch: not every pixel counts alike
    assert np.all(np.abs(counts - np.floor(2.37 / cam.c_on)) <= 2)


def test_photoreceptor_delays_but_keeps_the_count_in_bright_light():
    settings = EventCameraSettings(leak_hz=0.0, shot_noise_hz=0.0, refractory_us=0.0, threshold_sigma=0.0)
    n_pix, t0, t1 = 50, 0.01, 0.02
    times, steps = _ramp_steps(100, t0, t1, 0.05)
    A, P = _ramp_irradiance(times, n_pix, math.log(2.0), 1.5, t0, t1)
    cam = EventCamera(settings, n_pix, seed=0, camera=0)
    cam.initialise(A[0])
    t, i, p = cam.pixel_events(A, P, steps)
    counts = np.bincount(i, minlength=n_pix)
    assert np.all(np.abs(counts - 6) <= 1)
    tau = 1 / (2 * math.pi * settings.bandwidth_hz * 2.0 / 2.3)
    assert t.min() >= t0 and t.max() <= t1 + 6 * tau


def test_dark_pixels_are_slower():
    """The same step response takes longer at low irradiance (bandwidth grows with intensity)."""
    settings = EventCameraSettings(leak_hz=0.0, shot_noise_hz=0.0, refractory_us=0.0, threshold_sigma=0.0)
    first = []
    for level in (2.0, 0.002):
        steps = {"g": np.zeros(1, dtype=np.int64), "fa": np.zeros(1), "fb": np.ones(1), "ma": np.ones(1),
                 "mb": np.ones(1), "aa": np.ones(1), "ab": np.ones(1), "ta": np.zeros(1), "tb": np.full(1, 0.05)}
        A = np.full((2, 4), level, dtype=np.float32)
        P = np.full((2, 4), 2 * level, dtype=np.float32)
        cam = EventCamera(settings, 4, seed=0, camera=0)
        cam.initialise(A[0])
        t, i, p = cam.pixel_events(A, P, steps)
        assert np.all(p == 1)
        first.append(t.max())
    assert first[1] > 5 * first[0]


def test_kernel_equals_numpy_reference():
    rng = np.random.default_rng(5)
    settings = EventCameraSettings(refractory_us=50.0, leak_hz=3.0)
    n_pix, S = 300, 4
    A = rng.uniform(0.05, 2.0, (S, n_pix)).astype(np.float32)
    P = rng.uniform(0.0, 3.0, (S, n_pix)).astype(np.float32)
    geo_t = np.array([0.0, 0.002, 0.004, 0.005])
    ta = np.array([0.0, 0.001, 0.002, 0.0031, 0.004, 0.0045])
    tb = np.append(ta[1:], 0.005)
    g = np.clip(np.searchsorted(geo_t, 0.5 * (ta + tb), side="right") - 1, 0, S - 2)
    span = geo_t[g + 1] - geo_t[g]
    m = np.array([0.0, 1.0, 1.0, 0.0, 1.0, 0.0])
    steps = {"g": g, "fa": (ta - geo_t[g]) / span, "fb": (tb - geo_t[g]) / span, "ma": m, "mb": m,
             "aa": np.linspace(0.9, 1.1, 6), "ab": np.linspace(0.95, 1.15, 6), "ta": ta, "tb": tb}
    cam = EventCamera(settings, n_pix, seed=1, camera=1)
    cam.initialise(A[0])
    state = {"lf": cam.lf.copy(), "ref": cam.ref.copy(), "last_t": cam.last_t.copy(), "c_on": cam.c_on,
             "c_off": cam.c_off}
    A_before = A.copy()
    t, i, p = cam.pixel_events(A, P, steps)
    order = np.lexsort((t, i))
    t_ref, i_ref, p_ref = event_block_reference(A, P, steps, state, settings)
    assert t.size > 1000
    np.testing.assert_array_equal(i[order], i_ref)
    np.testing.assert_array_equal(p[order], p_ref)
    np.testing.assert_allclose(t[order], t_ref, rtol=0, atol=1e-9)  # 1 ns; the solver stops at 0.1 ns steps
    np.testing.assert_allclose(cam.lf, state["lf"], rtol=1e-12)
    np.testing.assert_allclose(cam.ref, state["ref"], rtol=1e-12)
    np.testing.assert_array_equal(A, A_before)


def test_shot_noise_rate_grows_in_the_dark_and_is_bounded():
    s = EventCameraSettings(shot_noise_hz=2.0, shot_noise_dark_gain=4.0)
    r = shot_noise_rate_hz(np.array([4.0, 1.0, 0.25, 1e-6]), s)
    np.testing.assert_allclose(r, [1.0, 2.0, 4.0, 8.0])


def test_arbiter_delays_then_drops_a_burst():
    n = 5000
    t_in = np.zeros(n)  # 5000 events at once through a 1 M ev/s arbiter with 2 ms patience
    out = np.empty(n)
    keep = np.empty(n, dtype=bool)
    last, dropped, delayed, max_delay = readout_kernel(t_in, 1e-6, 2e-3, -np.inf, out, keep)
    assert dropped == n - 2001 and keep.sum() == 2001
    assert np.all(np.diff(out[keep]) > 0)
    assert abs(max_delay - 2e-3) < 1e-9 and delayed == 2000


def _constant_steps(t_end, n=1, m=1.0):
    edges = np.linspace(0.0, t_end, n + 1)
    j = n
    return {"g": np.zeros(j, dtype=np.int64), "fa": edges[:-1] / t_end, "fb": edges[1:] / t_end,
            "ma": np.full(j, m), "mb": np.full(j, m), "aa": np.ones(j), "ab": np.ones(j),
            "ta": edges[:-1], "tb": edges[1:]}


def test_refractory_period_drops_crossings_but_the_level_follows():
    settings = EventCameraSettings(photoreceptor=False, leak_hz=0.0, shot_noise_hz=0.0, refractory_us=100.0,
                                   threshold_sigma=0.0)
    A = np.full((2, 10), 0.5, dtype=np.float32)
    P = np.full((2, 10), 0.5 * (math.exp(2.0) - 1), dtype=np.float32)   # a jump of 2 log units = 8 C
    cam = EventCamera(settings, 10, seed=0, camera=0)
    cam.initialise(A[0])
    t, i, p = cam.pixel_events(A, P, _constant_steps(0.01))
    assert np.all(np.bincount(i, minlength=10) == 1) and np.all(t == 0.0)   # all 7–8 crossings at once
    t2, i2, _ = cam.pixel_events(A, P, _constant_steps(0.01))
    assert t2.size == 0   # the memorised level followed the input: no late burst


def test_leak_events_come_at_the_leak_rate():
    settings = EventCameraSettings(leak_hz=2.0, shot_noise_hz=0.0, threshold_sigma=0.0)
    n = 500
    A = np.full((2, n), 1.0, dtype=np.float32)
    P = np.zeros_like(A)
    cam = EventCamera(settings, n, seed=4, camera=0)
    cam.initialise(A[0])
    for second in range(3):   # 3 s in 10 ms steps; after 2 s of settling the rate is the leak rate
        steps = _constant_steps(1.0, 100, m=0.0)
        steps["ta"] = steps["ta"] + second
        steps["tb"] = steps["tb"] + second
        t, i, p = cam.pixel_events(A, P, steps)
    assert np.all(p == 1)
    assert abs(t.size / n - settings.leak_hz) < 0.1
