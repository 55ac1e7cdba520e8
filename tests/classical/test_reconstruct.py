"""Complementary-filter reconstruction: kernel vs reference, closed forms, streaming, SGM baseline."""

import numpy as np
import pytest

import hybridstereo
from hybridstereo import EventFormatError, EventStream, ShapeError
from hybridstereo.classical import (ClassicalError, IntensityReconstructor, ReconstructionSettings, reconstruct,
                                    sgm_on_reconstruction)
from hybridstereo.classical import _reference as ref


def _random_stream(rng, n=3000, shape=(8, 9), duration_us=200_000):
    t = np.sort(rng.integers(0, duration_us, n))
    return EventStream.from_arrays(x=rng.integers(0, shape[1], n), y=rng.integers(0, shape[0], n), t=t,
                                   p=rng.integers(0, 2, n), width=shape[1], height=shape[0])


def test_kernel_matches_reference(rng):
    s = _random_stream(rng)
    settings = ReconstructionSettings(cutoff_hz=20.0, contrast_on=0.25, contrast_off=0.15)
    rec = IntensityReconstructor(8, 9, settings=settings).push(s)
    log_ref, t_ref = ref.leaky_integrate_reference(s.events, (8, 9), settings.alpha_per_us, 0.25, 0.15)
    np.testing.assert_allclose(rec._log, log_ref, rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(rec._t, t_ref)


def test_closed_form_decay():
    settings = ReconstructionSettings(cutoff_hz=10.0, contrast_on=0.2)
    s = EventStream.from_arrays(x=[3, 3, 3], y=[1, 1, 1], t=[1000, 1000, 1000], p=[1, 1, 1], width=5, height=4)
    rec = IntensityReconstructor(4, 5, settings=settings).push(s)
    for dt_us in (0, 10_000, 50_000):
        img = rec.log_image(1000 + dt_us)
        assert img[1, 3] == pytest.approx(0.6 * np.exp(-2 * np.pi * 10.0 * dt_us * 1e-6), rel=1e-6)
        assert np.count_nonzero(img) == 1
    assert rec.image(1000)[1, 3] == pytest.approx(np.exp(0.6), rel=1e-6)


def test_complementary_filter_relaxes_to_frame():
    settings = ReconstructionSettings(cutoff_hz=50.0, contrast_on=0.3, frame_eps=1.0)
    frame = np.arange(20, dtype=np.float64).reshape(4, 5) * 10
    rec = IntensityReconstructor(4, 5, settings=settings).push_frame(frame, 0)
    np.testing.assert_allclose(rec.log_image(0), np.log(frame + 1.0), rtol=1e-6)
    rec.push(EventStream.from_arrays(x=[2], y=[2], t=[100], p=[1], width=5, height=4))
    assert rec.log_image(100)[2, 2] == pytest.approx(np.log(frame[2, 2] + 1) + 0.3, rel=1e-6)
    late = rec.log_image(1_000_000)  # 50 Hz cut-off: the event has faded, the frame remains
    np.testing.assert_allclose(late, np.log(frame + 1.0), rtol=1e-6)


def test_chunked_pushes_equal_one_push_and_reconstruct(rng):
    s = _random_stream(rng)
    whole = IntensityReconstructor(8, 9).push(s).log_image(200_000)
    rec = IntensityReconstructor(8, 9)
    for a, b in ((0, 1000), (1000, 1001), (1001, 3000)):
        rec.push(s[a:b])
    np.testing.assert_array_equal(rec.log_image(200_000), whole)
    times = [50_000, 120_000, 200_000]
    batch = reconstruct(s, times)
    assert batch.shape == (3, 1, 8, 9) and reconstruct(s, 120_000).shape == (1, 8, 9)  # [N, 1, H, W] / [1, H, W]
    np.testing.assert_array_equal(batch[2, 0], whole)
    np.testing.assert_array_equal(reconstruct(s, 120_000), batch[1])


def test_reconstruct_with_frames_matches_manual(rng):
    s = _random_stream(rng)
    frames = rng.random((2, 8, 9)) * 100
    out = reconstruct(s, [150_000], frames=frames, frame_times_us=[40_000, 90_000])
    rec = IntensityReconstructor(8, 9, t0_us=int(s.t[0]))
    rec.push(s.window(0, 40_000)).push_frame(frames[0], 40_000)
    rec.push(s.window(40_000, 90_000)).push_frame(frames[1], 90_000)
    rec.push(s.window(90_000, 150_000))
    np.testing.assert_allclose(out[0, 0], rec.log_image(150_000), rtol=1e-6)


def test_order_and_shape_checks(rng):
    s = _random_stream(rng)
    rec = IntensityReconstructor(8, 9).push(s)
    with pytest.raises(EventFormatError, match="before"):
        rec.push(s[:10])
    with pytest.raises(EventFormatError, match="before"):
        rec.log_image(0)
    with pytest.raises(EventFormatError, match="sensor"):
        IntensityReconstructor(9, 8).push(s)
    with pytest.raises(ShapeError, match="frame"):
        rec.push_frame(np.zeros((3, 3)), 10**7)
    with pytest.raises(ClassicalError):
        ReconstructionSettings(contrast_on=0.0)
    with pytest.raises(EventFormatError, match="non-decreasing"):
        reconstruct(s, [5, 4])


def test_sgm_on_reconstruction_slanted_plane(slanted_pair):
    left, right, _ = slanted_pair
    truth = hybridstereo.synthetic.slanted_plane_disparity()
    # 42 ms: just after an ON edge (37.5 ms) of the 60 Hz blinking pattern, dots are bright
    for matcher in ("opencv", "census"):
        d = sgm_on_reconstruction(left, right, 42_000, matcher=matcher, max_disp=64,
                                  settings=ReconstructionSettings(cutoff_hz=20.0))
        ok = np.isfinite(d)
        assert ok.mean() > 0.6, matcher
        assert np.abs(d[ok] - truth[ok]).mean() < 0.5, matcher
