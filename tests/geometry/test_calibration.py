"""StereoCalibration: validation, OpenCV rectification, ideal rig, reprojection."""

import cv2
import numpy as np
import pytest

from hybridstereo.geometry import CalibrationError, StereoCalibration


def distorted_rig(model="radtan", alpha=0.0):
    K_l = np.array([[330.0, 0.0, 170.0], [0.0, 331.0, 128.0], [0.0, 0.0, 1.0]])
    K_r = np.array([[327.0, 0.0, 175.0], [0.0, 328.5, 133.0], [0.0, 0.0, 1.0]])
    if model == "radtan":
        d_l, d_r = [-0.30, 0.10, 0.001, -0.002, 0.0], [-0.28, 0.09, 0.0, 0.001, 0.0]
    else:
        d_l, d_r = [0.05, -0.01, 0.002, 0.0], [0.04, -0.008, 0.001, 0.0]
    R = cv2.Rodrigues(np.array([0.01, -0.02, 0.005]))[0]
    return StereoCalibration(K_left=K_l, dist_left=d_l, K_right=K_r, dist_right=d_r, R=R,
                             T=[-0.06, 0.001, 0.002], width=346, height=260, distortion_model=model, alpha=alpha)


def test_ideal_rig_is_exact():
    c = StereoCalibration.ideal()
    assert c.is_rectified and c.size == (346, 260) and c.shape == (260, 346)
    assert c.focal_px == 340.0 and c.baseline_m == pytest.approx(0.059, abs=1e-15)
    assert (c.cx_px, c.cy_px) == (172.5, 129.5)
    np.testing.assert_array_equal(c.R1, np.eye(3))
    np.testing.assert_array_equal(c.R2, np.eye(3))
    np.testing.assert_array_equal(c.P1, [[340, 0, 172.5, 0], [0, 340, 129.5, 0], [0, 0, 1, 0]])
    assert c.P2[0, 3] == pytest.approx(-340 * 0.059)
    # Q maps (x, y, d, 1) to homogeneous 3D: Z = f·B/d
    X = c.Q @ np.array([172.5, 129.5, 10.0, 1.0])
    assert X[2] / X[3] == pytest.approx(340 * 0.059 / 10.0)


def test_ideal_matches_opencv_stereo_rectify():
    c = StereoCalibration.ideal(cx=170.0, cy=130.0)
    R1, R2, P1, P2, Q, _, _ = cv2.stereoRectify(c.K_left, c.dist_left, c.K_right, c.dist_right, c.size, c.R,
                                                c.T.reshape(3, 1), flags=cv2.CALIB_ZERO_DISPARITY, alpha=0.0)
    np.testing.assert_allclose(c.P1, P1, atol=1e-9)
    np.testing.assert_allclose(c.P2, P2, atol=1e-9)
    np.testing.assert_allclose(c.Q, Q, atol=1e-9)


@pytest.mark.parametrize("model", ["radtan", "equidistant"])
def test_distorted_rig_rectification(model):
    c = distorted_rig(model)
    assert not c.is_rectified
    for R in (c.R1, c.R2):
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-9)
    # CALIB_ZERO_DISPARITY: one principal point; the pair is horizontal
    assert c.P1[0, 2] == pytest.approx(c.P2[0, 2]) and c.P1[1, 2] == pytest.approx(c.P2[1, 2])
    assert c.P2[1, 3] == 0 and c.P2[0, 3] < 0
    assert c.baseline_m == pytest.approx(np.linalg.norm(c.T), rel=1e-9)
    # the rectified frames differ only by the baseline: R2·R·R1ᵀ = I
    np.testing.assert_allclose(c.R2 @ c.R @ c.R1.T, np.eye(3), atol=1e-9)


def test_arrays_are_read_only_copies():
    K = np.array([[300.0, 0, 170], [0, 300, 130], [0, 0, 1]])
    c = StereoCalibration(K_left=K, dist_left=np.zeros(5), K_right=K, dist_right=np.zeros(5), R=np.eye(3),
                          T=[-0.05, 0, 0], width=346, height=260)
    K[0, 0] = 1.0
    assert c.K_left[0, 0] == 300.0
    with pytest.raises(ValueError):
        c.P1[0, 0] = 5.0
    with pytest.raises(AttributeError):
        c.width = 10


@pytest.mark.parametrize(
    "change, message",
    [
        ({"K_left": np.eye(2)}, "K_left"),
        ({"K_left": [[-1, 0, 1], [0, 1, 1], [0, 0, 1]]}, "fx, fy > 0"),
        ({"dist_left": [0.1, 0.2, 0.3]}, "dist_left"),
        ({"R": np.diag([1.0, 1.0, -1.0])}, "rotation"),
        ({"T": [0.0, 0.0, 0.0]}, "baseline is zero"),
        ({"T": [0.06, 0.0, 0.0]}, "swap the cameras"),
        ({"T": [0.0, -0.06, 0.0]}, "vertical"),
        ({"width": 0}, "width"),
        ({"distortion_model": "fov"}, "unknown distortion model"),
        ({"alpha": 2.0}, "alpha"),
        ({"R1": np.eye(3)}, "missing"),
    ],
)
def test_bad_values_raise_named_errors(change, message):
    K = np.array([[300.0, 0.0, 170.0], [0.0, 300.0, 130.0], [0.0, 0.0, 1.0]])
    base = dict(K_left=K, dist_left=np.zeros(5), K_right=K, dist_right=np.zeros(5), R=np.eye(3), T=[-0.06, 0, 0],
                width=346, height=260)
    base.update(change)
    with pytest.raises(CalibrationError, match=message):
        StereoCalibration(**base)


def test_replace_recomputes_and_allclose():
    c = distorted_rig()
    c2 = c.replace(alpha=1.0)
    assert c2.alpha == 1.0 and not np.allclose(c2.P1, c.P1)
    assert c.replace(alpha=0.0).allclose(c)
    assert not c.allclose(c2)


def test_rectified_calibration_and_reproject():
    c = distorted_rig()
    r = c.rectified()
    assert r.is_rectified
    assert r.focal_px == pytest.approx(c.focal_px) and r.baseline_m == pytest.approx(c.baseline_m)
    disp = np.full((260, 346), 8.0, dtype=np.float32)
    disp[0, 0] = np.nan
    disp[0, 1] = 0.0
    pts = c.reproject(disp)
    assert pts.shape == (260, 346, 3) and pts.dtype == np.float32
    assert np.isnan(pts[0, 0]).all() and np.isnan(pts[0, 1]).all()
    np.testing.assert_allclose(pts[1:, :, 2], c.focal_px * c.baseline_m / 8.0, rtol=1e-5)
    # the principal point looks straight ahead
    yc, xc = int(round(c.cy_px)), int(round(c.cx_px))
    assert abs(pts[yc, xc, 0]) < 0.01 and abs(pts[yc, xc, 1]) < 0.01
