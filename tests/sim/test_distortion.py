"""Lens distortion of the simulated rig: raw events, rectified ground truth, calibration that undoes it."""

import numpy as np
import pytest
from scipy.ndimage import gaussian_filter

from hybridstereo.geometry import StereoCalibration, StereoRectifier
from hybridstereo.sim import (ProjectorSettings, RaycastSource, RigSettings, Scene, SceneObject, SimulationError,
                              SimulationSettings, Texture, make_dot_pattern, simulate_sequence, write_sequence)
from hybridstereo.sim._lens import distort_normalized, pixel_rays, undistort_normalized

BARREL = (-0.3, 0.1, 0.0, 0.0)           # a strong (wide-angle) barrel lens, k3 = 0
LENS_L = (-0.3, 0.1, 0.002, -0.001, 0.0)
LENS_R = (-0.28, 0.09, -0.001, 0.0015, 0.01)


def _rig(width, height, **kw):
    return RigSettings(width=width, height=height, focal_px=340.608 * width / 346, **kw)


def _event_image(stream):
    img = np.zeros(stream.shape)
    np.add.at(img, (stream.y, stream.x), 1)
    return img


def _corr_under(left, right, d):
    """Correlation of left pixels with the right pixels the disparity says they see."""
    yy, xx = np.nonzero(np.isfinite(d))
    xr = np.rint(xx - d[yy, xx]).astype(int)
    ok = (xr >= 0) & (xr < d.shape[1])
    return np.corrcoef(left[yy[ok], xx[ok]], right[yy[ok], xr[ok]])[0, 1]


def test_zero_distortion_is_bit_identical_to_the_default(small_rig):
    base = SimulationSettings.from_preset("indoor", duration_s=0.05, seed=2, rig=small_rig)
    zero = base.replace(rig=_rig(80, 60, distortion_left=(0, 0, 0, 0), distortion_right=(0.0,) * 5))
    a, b = simulate_sequence(base), simulate_sequence(zero)
    assert len(a.left) > 100
    assert a.left.equals(b.left) and a.right.equals(b.right)
    np.testing.assert_array_equal(a.disparity, b.disparity)
    assert b.calibration.is_rectified and b.meta["rectified"]


def test_pixel_rays_invert_the_radtan_model_like_opencv():
    import cv2

    w, h, f = 120, 90, 118.0
    rays = pixel_rays(w, h, f, LENS_L)
    assert rays.shape == (h, w, 2) and rays.flags.c_contiguous
    xd, yd = distort_normalized(rays[..., 0], rays[..., 1], LENS_L)
    yy, xx = np.mgrid[0:h, 0:w]
    np.testing.assert_allclose(xd * f + (w - 1) / 2, xx, atol=1e-9)
    np.testing.assert_allclose(yd * f + (h - 1) / 2, yy, atol=1e-9)
    # OpenCV's forward model of the same coefficients sends the rays back to the pixel centres
    pts = np.stack([rays[..., 0].ravel(), rays[..., 1].ravel(), np.ones(w * h)], axis=-1)
    K = np.array([[f, 0, (w - 1) / 2], [0, f, (h - 1) / 2], [0, 0, 1]])
    proj, _ = cv2.projectPoints(pts, np.zeros(3), np.zeros(3), K, np.array(LENS_L))
    np.testing.assert_allclose(proj.reshape(h, w, 2), np.stack([xx, yy], axis=-1), atol=1e-7)
    x, y, res = undistort_normalized(0.4, -0.3, LENS_L)
    assert res < 1e-14 and np.hypot(x - 0.4, y + 0.3) > 0.04


def test_an_off_axis_sphere_images_where_opencv_projects_it():
    import cv2

    rig = _rig(160, 120, distortion_left=LENS_L, distortion_right=LENS_R)
    centre = np.array([0.5, -0.32, 1.0])
    scene = Scene((SceneObject("sphere", (0.02,), tuple(centre), Texture.constant(0.5)),), ambient=1.0)
    pj = ProjectorSettings(enabled=False)
    s = RaycastSource(scene, rig, pj, make_dot_pattern(pj, 0)).sample(0.0)
    K = np.array([[rig.focal_px, 0, rig.cx], [0, rig.focal_px, rig.cy], [0, 0, 1]])
    for cam, lens in ((0, LENS_L), (1, LENS_R)):
        p = centre - [cam * rig.baseline_m, 0, 0]
        want, _ = cv2.projectPoints(p[None], np.zeros(3), np.zeros(3), K, np.array(lens))
        yy, xx = np.nonzero(s.object_id[cam] == 0)
        assert len(xx) > 20
        pinhole = K[:2, :2] @ (p[:2] / p[2]) + K[:2, 2]
        assert np.hypot(*(want.ravel() - pinhole)) > 5        # the lens moves it by several pixels
        assert np.hypot(xx.mean() - want[0, 0, 0], yy.mean() - want[0, 0, 1]) < 0.3


def test_ground_truth_stays_in_the_rectified_frame():
    scene = Scene((SceneObject("plane", (20.0, 20.0), (0.0, 0.0, 2.0), Texture.constant(0.5)),
                   SceneObject("box", (0.3, 0.3, 0.3), (0.1, 0.0, 1.0), Texture.constant(0.5))), ambient=1.0)
    pj = ProjectorSettings()
    plain = RaycastSource(scene, _rig(64, 48), pj, make_dot_pattern(pj, 0))
    lens = RaycastSource(scene, _rig(64, 48, distortion_left=BARREL, distortion_right=BARREL), pj,
                         make_dot_pattern(pj, 0))
    for got, want in zip(lens.ground_truth(0.0), plain.ground_truth(0.0)):
        np.testing.assert_array_equal(got, want)
    # while the raw views differ from the pinhole ones
    assert not np.array_equal(lens.sample(0.0).object_id, plain.sample(0.0).object_id)


def test_rectifying_with_the_written_calibration_undoes_the_lens(tmp_path):
    from hybridstereo.io.dataset import open_sequence

    rig_kw = dict(width=160, height=120)
    plain = SimulationSettings.from_preset("static", duration_s=0.05, motion="static", rig=_rig(**rig_kw))
    lens = plain.replace(rig=_rig(**rig_kw, distortion_left=BARREL, distortion_right=BARREL))
    write_sequence(lens, tmp_path / "seq")
    calib = StereoCalibration.from_yaml(tmp_path / "seq" / "calibration" / "cam_to_cam.yaml")
    np.testing.assert_allclose(calib.dist_left, BARREL + (0.0,))
    assert calib.focal_px == pytest.approx(lens.rig.focal_px) and calib.baseline_m == pytest.approx(0.059428)
    seq = open_sequence(tmp_path / "seq")
    left, right = seq.events("left"), seq.events("right")
    d = seq.disparity(0)
    raw_l, raw_r = _event_image(left), _event_image(right)
    rect_l, rect_r, dropped = StereoRectifier(calib).rectify(left, right)
    rl, rr = _event_image(rect_l), _event_image(rect_r)
    assert 0 < dropped["left"] < 0.2 * len(left)   # raw corners see past the rectified frame
    raw, rect = _corr_under(raw_l, raw_r, d), _corr_under(rl, rr, d)
    assert rect > 0.45 and rect > raw + 0.15
    assert rect > max(_corr_under(rl, np.roll(rr, s, axis=1), d) for s in (-2, -1, 1, 2)) + 0.15
    # dots of the rectified run land where the lens-free run puts them (within a pixel)
    ref = _event_image(simulate_sequence(plain).left)
    blur = lambda a: gaussian_filter(a, 1.0)[8:-8, 8:-8].ravel()  # noqa: E731
    shifted = {(dy, dx): np.corrcoef(blur(np.roll(rl, (dy, dx), axis=(0, 1))), blur(ref))[0, 1]
               for dy in (-1, 0, 1) for dx in (-1, 0, 1)}
    assert shifted[0, 0] > 0.9 and shifted[0, 0] == max(shifted.values())
    assert np.corrcoef(blur(raw_l), blur(ref))[0, 1] < 0.75


@pytest.mark.parametrize("value, match", [
    ((-0.3, 0.1), "4 or 5 numbers"),
    ((0.1, 0.0, 0.0, 0.0, 0.0, 0.0), "4 or 5 numbers"),
    ("k1", "4 or 5 numbers"),
    (0.2, "4 or 5 numbers"),
    ((float("nan"), 0, 0, 0), "finite"),
    ((-2.0, 0.0, 0.0, 0.0), "not one-to-one"),
    ((0.0, 0.0, 3.0, 0.0), "cannot be inverted"),
])
def test_bad_coefficients_raise_naming_the_field(value, match):
    with pytest.raises(SimulationError, match=match) as err:
        RigSettings(distortion_right=value)
    assert "RigSettings.distortion_right" in str(err.value)
    with pytest.raises(SimulationError, match="RigSettings.distortion_left"):
        RigSettings(distortion_left=value)


def test_real_pair_source_is_seen_through_the_lens():
    import dataclasses

    from scipy.ndimage import map_coordinates

    from hybridstereo.geometry import forward_rectify_map
    from hybridstereo.sim import motorcycle_settings, stereo_pair_source
    from hybridstereo.sim._simulate import ideal_calibration

    plain_s = motorcycle_settings(duration_s=0.05, width=96)
    lens_s = plain_s.replace(rig=dataclasses.replace(plain_s.rig, distortion_left=LENS_L, distortion_right=LENS_R))
    plain, lens = stereo_pair_source(plain_s), stereo_pair_source(lens_s)
    for got, want in zip(lens.ground_truth(0.0), plain.ground_truth(0.0)):
        np.testing.assert_array_equal(got, want)
    a, b = lens.sample(0.0), plain.sample(0.0)
    calib = ideal_calibration(lens_s)
    h, w = lens_s.rig.height, lens_s.rig.width
    for cam, side in enumerate(("left", "right")):
        m = forward_rectify_map(calib, side)       # OpenCV: raw pixel → rectified position
        inside = (m[..., 0] >= 0) & (m[..., 0] <= w - 1) & (m[..., 1] >= 0) & (m[..., 1] <= h - 1)
        want = map_coordinates(b.ambient[cam].astype(np.float64), [m[..., 1], m[..., 0]], order=1)
        np.testing.assert_allclose(a.ambient[cam][inside], want[inside], atol=1e-3)
        assert np.abs(a.ambient[cam] - b.ambient[cam]).max() > 0.1
