"""Ray caster and shading: analytic depths, disparity with occlusion, projector shadows, kernel = Python."""

import math

import numpy as np
import pytest

from hybridstereo.sim import (ProjectorSettings, RaycastSource, RigSettings, Scene, SceneObject, Texture,
                              disparity_from_depths, make_dot_pattern)
from hybridstereo.sim._kernels import cast_rays_kernel, cast_rays_kernel_serial

RIG = RigSettings(width=64, height=48, focal_px=63.0, baseline_m=0.06)


def _source(objects, projector=None, rig=RIG):
    projector = projector or ProjectorSettings()
    return RaycastSource(Scene(tuple(objects), ambient=1.0), rig, projector, make_dot_pattern(projector, 0))


def _wall(z=2.0, albedo=0.5):
    return SceneObject("plane", (20.0, 20.0), (0.0, 0.0, z), Texture.constant(albedo))


def test_fronto_parallel_plane_has_exact_depth_and_disparity():
    src = _source([_wall(2.0)])
    s = src.sample(0.0)
    np.testing.assert_allclose(s.depth_m, 2.0, rtol=1e-12)
    depth, d = src.ground_truth(0.0, s)
    expected = RIG.focal_px * RIG.baseline_m / 2.0
    valid = np.isfinite(d)
    np.testing.assert_allclose(d[valid], expected, rtol=1e-6)
    # right twins left of the sensor edge do not exist
    cols = np.arange(RIG.width)
    assert np.all(valid == (cols - expected >= -0.5)[None, :])
    np.testing.assert_allclose(s.ambient, 0.5, rtol=1e-6)


def test_sphere_depth_at_the_centre_and_box_face():
    src = _source([SceneObject("sphere", (0.5,), (0.0, 0.0, 3.0), Texture.constant(0.5)),
                   SceneObject("box", (0.2, 0.2, 0.2), (0.0, 0.0, 1.0), Texture.constant(0.5))])
    s = src.sample(0.0)
    cx, cy = RIG.width // 2, RIG.height // 2
    # the principal point is at (W−1)/2: the four central pixels are symmetric about it
    assert abs(s.depth_m[0, cy, cx] - 0.9) < 1e-6          # box front face at z = 1 − 0.1
    assert s.object_id[0, cy, cx] == 1
    edge = int(RIG.cx + 0.3 * RIG.focal_px / 2.5)          # inside the sphere, outside the box
    z = s.depth_m[0, cy, edge]
    x = (edge - RIG.cx) * z / RIG.focal_px
    y = (cy - RIG.cy) * z / RIG.focal_px
    assert abs(math.sqrt(x * x + y * y + (z - 3.0) ** 2) - 0.5) < 1e-6
    assert np.isnan(s.depth_m[0, 0, 0]) and s.object_id[0, 0, 0] == -1


def test_disparity_is_nan_where_the_right_camera_is_occluded():
    src = _source([_wall(3.0), SceneObject("box", (0.3, 2.0, 0.1), (0.0, 0.0, 1.0), Texture.constant(0.5))])
    depth, d = src.ground_truth(0.0)
    row = d[RIG.height // 2]
    wall = np.isclose(depth[RIG.height // 2], 3.0)
    # wall pixels just left of the box are hidden from the right camera (which sits to the right)
    box_cols = np.flatnonzero(~wall)
    d_wall_px = RIG.focal_px * RIG.baseline_m / 3.0
    hidden = np.flatnonzero(wall & np.isnan(row) & (np.arange(RIG.width) - d_wall_px >= -0.5))
    assert hidden.size >= 2 and hidden.max() == box_cols.min() - 1
    d_box = RIG.focal_px * RIG.baseline_m / 0.95
    d_wall = RIG.focal_px * RIG.baseline_m / 3.0
    assert abs(hidden.size - (d_box - d_wall)) <= 2


def test_projector_shadow_falls_where_the_projector_cannot_see():
    proj = ProjectorSettings(offset_m=(0.3, 0.0, 0.0), background=0.5)
    free = _source([_wall(2.0)], proj).sample(0.0)
    blocked = _source([_wall(2.0), SceneObject("box", (0.2, 0.2, 0.2), (0.0, 0.0, 1.0), Texture.constant(0.5))],
                      proj).sample(0.0)
    on_wall = blocked.object_id[0] == 0
    assert np.all(free.projector[0] > 0)
    shadow = on_wall & (blocked.projector[0] == 0)
    assert shadow.sum() > 20
    # projector to the right of the camera → the shadow lies left of the box
    box_x = np.flatnonzero((blocked.object_id[0] == 1).any(axis=0))
    assert np.flatnonzero(shadow.any(axis=0)).max() < box_x.max()


def test_projector_off_gives_no_pattern_and_inverse_square_falloff():
    off = _source([_wall(2.0)], ProjectorSettings(enabled=False)).sample(0.0)
    assert np.all(off.projector == 0)
    flat = ProjectorSettings(background=1.0, offset_m=(0.0, 0.0, 0.0))
    near = _source([_wall(1.0)], flat).sample(0.0).projector[0]
    far = _source([_wall(2.0)], flat).sample(0.0).projector[0]
    c = (RIG.height // 2, RIG.width // 2)
    assert abs(near[c] / far[c] - 4.0) < 0.01
    assert abs(near[c] - flat.power * 0.5) < 0.01   # power × pattern 1 × albedo 0.5 × cos 1 / 1 m²


@pytest.mark.parametrize("kernel", [cast_rays_kernel, cast_rays_kernel_serial])
def test_compiled_ray_caster_equals_its_python_source(kernel):
    from hybridstereo.sim import build_scene

    rig = RigSettings(width=12, height=9, focal_px=11.8)
    src = RaycastSource(build_scene("indoor", seed=1), rig, ProjectorSettings(),
                        make_dot_pattern(ProjectorSettings(), 0))
    table = src._object_arrays(0.3)
    outs = []
    for fn in (kernel, kernel.py_func):
        z, X, n = np.empty((9, 12)), np.empty((9, 12, 3)), np.empty((9, 12, 3))
        a, o = np.empty((9, 12)), np.empty((9, 12), dtype=np.int64)
        fn(np.eye(3), np.zeros(3), 11.8, 11.8, 5.5, 4.0, np.zeros((0, 0, 2)), table, src._hf_atlas, src._tex_atlas,
           z, X, n, a, o)
        outs.append((z, X, n, a, o))
    for got, want in zip(*outs):
        np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-12)
    assert len(set(outs[0][4].ravel())) >= 3


def test_disparity_from_depths_checks_visibility():
    zl = np.full((2, 10), 2.0)
    zr = zl.copy()
    zr[:, 3] = 0.5  # something near in the right view hides the left points that map there
    d = disparity_from_depths(zl, zr, focal_px=10.0, baseline_m=0.2)
    assert np.all(np.isnan(d[:, 4])) and np.all(np.isnan(d[:, 0]))
    np.testing.assert_allclose(d[:, 6:], 1.0)
