"""Settings validation, presets, textures, motion and the dot pattern / modulation."""

import math

import numpy as np
import pytest

from hybridstereo.sim import (PRESETS, Motion, ProjectorSettings, SceneObject, SimulationError, SimulationSettings,
                              Texture, build_scene, make_dot_pattern, modulation, rotation_matrix, square_edges)
from hybridstereo.sim._errors import ShapeError


@pytest.mark.parametrize("preset", PRESETS)
def test_every_preset_builds_with_every_condition(preset):
    for motion in ("static", "slow", "fast", "vibration"):
        scene = build_scene(preset, motion=motion, light="low", seed=4)
        assert scene.objects and scene.ambient > 0
        assert scene.is_static == (motion == "static" or (preset == "high-speed" and motion == "vibration"
                                                            and scene.camera_motion.is_static))
    s = SimulationSettings.from_preset(preset, duration_s=0.1, projector=False)
    assert s.preset == preset and not s.projector.enabled


def test_low_light_dims_the_ambient_only():
    normal, low = build_scene("indoor", light="normal"), build_scene("indoor", light="low")
    assert math.isclose(low.ambient, 0.03 * normal.ambient)


def test_texture_less_preset_has_uniform_albedo():
    for o in build_scene("texture-less", seed=1).objects:
        assert o.texture.image.std() == 0


@pytest.mark.parametrize("kwargs, match", [
    ({"preset": "moon"}, "preset"),
    ({"light": "dim"}, "light"),
    ({"motion": "warp"}, "motion"),
    ({"duration_s": 0}, "duration_s"),
    ({"seed": -1}, "seed"),
])
def test_bad_settings_raise_naming_the_field(kwargs, match):
    with pytest.raises(SimulationError, match=match):
        SimulationSettings(**kwargs)


def test_bad_projector_and_objects_raise():
    with pytest.raises(SimulationError, match="f_mod_hz"):
        ProjectorSettings(f_mod_hz=30_000)
    with pytest.raises(SimulationError, match="modulation"):
        ProjectorSettings(modulation="triangle")
    with pytest.raises(SimulationError, match="kind"):
        SceneObject("torus", (1, 1), (0, 0, 1), Texture.constant(0.5))
    with pytest.raises(ShapeError, match="Texture.image"):
        Texture(np.zeros(5))
    with pytest.raises(SimulationError, match="heights_m"):
        SceneObject("heightfield", (1, 1), (0, 0, 1), Texture.constant(0.5))


def test_textures_do_not_keep_a_reference_to_the_callers_array():
    img = np.full((4, 4), 0.5, dtype=np.float32)
    tex = Texture(img)
    img[:] = 0.9
    assert np.all(tex.image == 0.5) and not tex.image.flags.writeable


def test_motion_moves_at_the_stated_velocity_and_rate():
    m = Motion(velocity_mps=(0.5, 0.0, 0.0), angular_velocity_rps=(0.0, 1.0, 0.0))
    R, p = m.apply(np.eye(3), np.zeros(3), 2.0)
    np.testing.assert_allclose(p, [1.0, 0.0, 0.0])
    np.testing.assert_allclose(R, rotation_matrix([0.0, 2.0, 0.0]))
    assert math.isclose(np.degrees(np.arccos((np.trace(R) - 1) / 2)), np.degrees(2.0))
    v = Motion(vibration_m=(0.0, 0.002, 0.0), vibration_hz=25.0)
    assert abs(v.apply(np.eye(3), np.zeros(3), 0.01)[1][1] - 0.002) < 1e-12


def test_square_edges_are_exact_and_match_the_modulation():
    pj = ProjectorSettings(f_mod_hz=60.0)
    edges = square_edges(pj, 0.0, 0.1)
    np.testing.assert_allclose(edges[:4], [0.25 / 60, 0.75 / 60, 1.25 / 60, 1.75 / 60])
    assert edges.size == 12
    mid = 0.5 * (edges[:-1] + edges[1:])
    np.testing.assert_array_equal(modulation(pj, mid), np.arange(11) % 2 == 0)
    fast = square_edges(ProjectorSettings(f_mod_hz=20_000.0), 0.0, 0.01)
    assert fast.size == 400 and np.all(np.diff(fast) > 0)
    sine = ProjectorSettings(modulation="sine", f_mod_hz=50.0)
    np.testing.assert_allclose(modulation(sine, [0.0, 0.01, 0.02]), [0.0, 1.0, 0.0], atol=1e-12)


def test_dot_pattern_is_seeded_and_spans_the_field_of_view():
    pj = ProjectorSettings()
    a, b, c = make_dot_pattern(pj, 1), make_dot_pattern(pj, 1), make_dot_pattern(pj, 2)
    np.testing.assert_array_equal(a.image, b.image)
    assert not np.array_equal(a.image, c.image)
    assert a.image.min() >= pj.background - 1e-6 and a.image.max() <= 1.0
    assert math.isclose(2 * math.degrees(math.atan(a.image.shape[1] / 2 / a.fx)), 91.0, rel_tol=1e-3)
    assert math.isclose(2 * math.degrees(math.atan(a.image.shape[0] / 2 / a.fy)), 65.0, rel_tol=1e-3)
    assert 0.03 < (a.image > 0.5).mean() < 0.3


def test_public_submodules_named_in_the_issue():
    import hybridstereo.sim as sim
    from hybridstereo.sim import camera, dataset, projector, render, scene

    assert scene.build_scene is sim.build_scene and camera.EventCamera is sim.EventCamera
    assert projector.square_edges is sim.square_edges and render.RaycastSource is sim.RaycastSource
    assert dataset.simulate_dataset is sim.simulate_dataset
