"""End-to-end bars of the simulator: noise rate, 2·f_mod transitions, stereo consistency, chunking."""

import numpy as np
import pytest

from hybridstereo.events import EVENT_DTYPE, EventStream
from hybridstereo.sim import (ProjectorSettings, RigSettings, SimulationError, SimulationSettings, Simulator,
                              shot_noise_rate_hz, simulate_sequence)


def _settings(preset, rig, **kw):
    kw.setdefault("seed", 2)
    return SimulationSettings.from_preset(preset, rig=rig, **kw)


def test_result_shapes_sorted_streams_and_labels(small_rig):
    r = simulate_sequence(_settings("indoor", small_rig, duration_s=0.1))
    for s in (r.left, r.right):
        assert isinstance(s, EventStream) and s.events.dtype == EVENT_DTYPE
        assert s.shape == (60, 80) and len(s) > 100
        assert np.all(np.diff(s.t) >= 0) and s.t[0] >= 0
    np.testing.assert_array_equal(r.label_times_us, [50_000, 100_000])
    assert r.disparity.shape == (2, 60, 80) and r.disparity.dtype == np.float32
    valid = np.isfinite(r.disparity)
    assert valid.mean() > 0.7
    f, B = small_rig.focal_px, small_rig.baseline_m
    np.testing.assert_allclose(r.disparity[valid], (f * B / r.depth_m)[valid], rtol=1e-5)
    assert r.meta["preset"] == "indoor" and r.meta["projector"] == "on" and r.meta["seed"] == 2
    assert r.calibration.width == 80 and r.stats["left_events"] == len(r.left)
    assert r.frames_left.shape == (0, 60, 80)


def test_static_scene_projector_off_gives_only_noise_at_the_configured_rate(small_rig):
    s = _settings("static", small_rig, duration_s=1.0, projector=False, motion="static")
    sim = Simulator(s)
    ambient = sim.source.sample(0.0).ambient
    r = simulate_sequence(s)
    for cam, stream in enumerate((r.left, r.right)):
        expected = shot_noise_rate_hz(ambient[cam], s.camera).mean() + s.camera.leak_hz
        measured = len(stream) / (small_rig.width * small_rig.height) / s.duration_s
        assert abs(measured / expected - 1) < 0.2, (measured, expected)
        assert abs(stream.p.mean() - 0.5) < 0.05  # shot noise: both polarities alike


@pytest.mark.parametrize("f_mod_hz", [60.0, 250.0])
def test_projected_dots_fire_two_transitions_per_period(small_rig, f_mod_hz):
    duration = 0.5
    s = _settings("static", small_rig, duration_s=duration, motion="static",
                  projector=ProjectorSettings(f_mod_hz=f_mod_hz))
    sim = Simulator(s)
    smp = sim.source.sample(0.0)
    r = simulate_sequence(s)
    dots = np.flatnonzero((smp.projector[0] > 1.0 * smp.ambient[0]).ravel())
    assert dots.size > 30
    ev = r.left.events
    pix = ev["y"].astype(np.int64) * small_rig.width + ev["x"]
    rates = []
    for i in dots:
        p = ev["p"][pix == i]
        transitions = 1 + np.count_nonzero(np.diff(p.astype(np.int8))) if p.size else 0
        rates.append(transitions / duration)
    assert abs(np.median(rates) / (2 * f_mod_hz) - 1) < 0.05


def _event_image(stream):
    img = np.zeros(stream.shape)
    np.add.at(img, (stream.y, stream.x), 1)
    return img


def test_dot_at_left_xy_appears_on_the_right_at_x_minus_d():
    rig = RigSettings(width=160, height=120, focal_px=340.608 * 160 / 346)
    r = simulate_sequence(_settings("static", rig, duration_s=0.05, motion="static"))
    left, right = _event_image(r.left), _event_image(r.right)
    d = r.disparity[0]
    yy, xx = np.nonzero(np.isfinite(d))

    def corr(shift):
        xr = np.rint(xx - d[yy, xx] + shift).astype(int)
        ok = (xr >= 0) & (xr < rig.width)
        return np.corrcoef(left[yy[ok], xx[ok]], right[yy[ok], xr[ok]])[0, 1]

    true = corr(0)
    assert true > 0.6
    assert true > max(corr(-4), corr(4), corr(-8)) + 0.3


def test_chunked_equals_unchunked_bit_for_bit(small_rig):
    s = _settings("indoor", small_rig, duration_s=0.06, motion="fast")
    whole = simulate_sequence(s)
    for chunk_us in (10_000, 30_000):
        part = simulate_sequence(s, chunk_us=chunk_us)
        assert part.left.equals(whole.left) and part.right.equals(whole.right)
        np.testing.assert_array_equal(part.disparity, whole.disparity)
        assert part.stats["left_dropped"] == whole.stats["left_dropped"]
    assert len(whole.left) > 1000
    other = simulate_sequence(s.replace(seed=3))
    assert not other.left.equals(whole.left)


def test_chunk_boundaries_must_be_on_blocks(small_rig):
    sim = Simulator(_settings("static", small_rig, duration_s=0.02))
    with pytest.raises(SimulationError, match="multiple of sampling.block_us"):
        sim.run(7_000)
    with pytest.raises(SimulationError, match="until_us"):
        sim.run(30_000)
    with pytest.raises(SimulationError, match="chunk_us"):
        next(sim.chunks(1234))


def test_aps_frames_expose_and_blur(small_rig):
    from hybridstereo.sim import APSSettings

    s = _settings("indoor", small_rig, duration_s=0.1, aps=APSSettings(rate_hz=20.0, exposure_us=20_000.0))
    r = simulate_sequence(s)
    assert r.frames_left.shape == (2, 60, 80) and r.frames_left.dtype == np.uint8
    np.testing.assert_array_equal(r.frame_times_us, [50_000, 100_000])
    assert 20 < r.frames_left.mean() < 235 and r.frames_left.std() > 5
    low = simulate_sequence(s.replace(light="low"))
    assert low.frames_left.mean() < 0.2 * r.frames_left.mean()


def test_aps_motion_blur_grows_with_exposure(small_rig):
    from hybridstereo.sim import (APSSettings, Motion, RaycastSource, Scene, SceneObject, Texture,
                                  make_dot_pattern)

    wall = SceneObject("plane", (10.0, 10.0), (0.0, 0.0, 1.0), Texture.image_texture("brick", size_m=0.3),
                       motion=Motion(velocity_mps=(1.0, 0.0, 0.0)))  # ≈ 79 px/s sideways

    def sharpness(exposure_us):
        s = _settings("static", small_rig, duration_s=0.05, projector=False,
                      aps=APSSettings(rate_hz=20.0, exposure_us=exposure_us, read_noise_e=0.0, full_well=1e7))
        src = RaycastSource(Scene((wall,)), small_rig, s.projector, make_dot_pattern(s.projector, 0))
        frame = simulate_sequence(s, source=src).frames_left[0].astype(float)
        return np.abs(np.diff(frame, axis=1)).mean()

    assert sharpness(40_000.0) < 0.8 * sharpness(1_000.0)


def test_settings_from_meta_json_replay_the_same_events(small_rig):
    import json

    s = _settings("indoor", small_rig, duration_s=0.05, seed=7, light="low",
                  projector=ProjectorSettings(f_mod_hz=75.0, offset_m=(0.03, 0.01, 0.0)))
    r = simulate_sequence(s)
    again = SimulationSettings.from_dict(json.loads(json.dumps(r.meta["settings"])))
    assert again == s
    np.testing.assert_array_equal(simulate_sequence(again).left.events, r.left.events)


def test_settings_from_dict_names_unknown_fields():
    data = SimulationSettings().to_dict()
    data["projector"]["power_w"] = 1.0
    with pytest.raises(SimulationError, match=r"settings\.projector has unknown field\(s\) \['power_w'\]"):
        SimulationSettings.from_dict(data)
    with pytest.raises(SimulationError, match="settings.rig must be a mapping"):
        SimulationSettings.from_dict({**SimulationSettings().to_dict(), "rig": 3})
