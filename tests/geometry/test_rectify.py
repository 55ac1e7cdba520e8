"""Event rectification through the forward table: known answers, drops, kernel = reference, h5 maps."""

import cv2
import numpy as np
import pytest

from hybridstereo import EVENT_DTYPE, EventStream
from hybridstereo.geometry import (
    CalibrationError,
    EventRectifier,
    StereoCalibration,
    StereoRectifier,
    forward_rectify_map,
    read_rectify_map_h5,
    write_rectify_map_h5,
)
from hybridstereo.geometry._kernels import remap_events_reference
from hybridstereo.geometry._rectify import pack_table

from .test_calibration import distorted_rig


def _project(model, X, rvec, tvec, K, dist):
    X = np.ascontiguousarray(X, dtype=np.float64).reshape(-1, 1, 3)
    if model == "equidistant":
        uv, _ = cv2.fisheye.projectPoints(X, rvec, tvec, K, np.asarray(dist).reshape(4, 1))
    else:
        uv, _ = cv2.projectPoints(X, rvec, tvec, K, dist)
    return uv.reshape(-1, 2)


def _backproject(model, uv, K, dist):
    """Normalised rays (x', y', 1) of raw pixels, iterated to convergence."""
    crit = (3, 200, 1e-14)
    pts = np.asarray(uv, dtype=np.float64).reshape(-1, 1, 2)
    if model == "equidistant":
        n = cv2.fisheye.undistortPoints(pts, K, np.asarray(dist).reshape(4, 1), criteria=crit)
    else:
        n = cv2.undistortPoints(pts, K, dist, criteria=crit)
    n = n.reshape(-1, 2)
    return np.hstack([n, np.ones((len(n), 1))])


def _rectified_projection(P, R1, X_left):
    h = (P @ np.vstack([(R1 @ X_left.T), np.ones(len(X_left))])).T
    return h[:, :2] / h[:, 2:]


def _stream(x, y, width=346, height=260, t=None, p=None):
    n = len(x)
    t = np.arange(n) if t is None else t
    p = np.arange(n) % 2 if p is None else p
    return EventStream.from_arrays(x=x, y=y, t=t, p=p, width=width, height=height)


@pytest.mark.parametrize("model", ["radtan", "equidistant"])
@pytest.mark.parametrize("side", ["left", "right"])
def test_known_3d_points_land_on_rectified_projection(model, side, rng):
    """Raw events at integer pixels of known 3D points → their rectified projection (P·R1·X) within 0.5 px."""
    c = distorted_rig(model)
    cam = c.camera(side)
    uv = np.stack([rng.integers(20, 326, 400), rng.integers(20, 240, 400)], axis=1)
    depth = rng.uniform(0.4, 3.0, len(uv))
    X_cam = _backproject(model, uv, cam["K"], cam["dist"]) * depth[:, None]
    # sanity: the 3D points project back onto the integer raw pixels
    zero = np.zeros(3)
    np.testing.assert_allclose(_project(model, X_cam, zero, zero, cam["K"], cam["dist"]), uv, atol=1e-6)
    X_left = X_cam if side == "left" else (c.R.T @ (X_cam - c.T).T).T
    if side == "right":  # the same points seen from the left camera: projectPoints with (R, T) agrees
        rvec = cv2.Rodrigues(c.R)[0]
        np.testing.assert_allclose(_project(model, X_left, rvec, c.T, c.K_right, c.dist_right), uv, atol=1e-6)
    expected = _rectified_projection(cam["P_rect"], c.R1, X_left)

    rect = EventRectifier(c, camera=side)
    inside = (expected[:, 0] > 0.5) & (expected[:, 0] < 345) & (expected[:, 1] > 0.5) & (expected[:, 1] < 259)
    order = np.arange(len(uv))
    out, n_dropped = rect.rectify(_stream(uv[inside, 0], uv[inside, 1], t=order[inside]))
    assert n_dropped == 0 and len(out) == inside.sum()
    got = np.stack([out.x, out.y], axis=1).astype(np.float64)
    err = np.abs(got - expected[inside])
    assert err.max() <= 0.5 + 1e-4
    # the unrounded forward map is sub-pixel exact
    m = rect.rectify_map[uv[inside, 1], uv[inside, 0]]
    np.testing.assert_allclose(m, expected[inside], atol=2e-3)


def test_stereo_pair_rows_agree_and_disparity_is_fB_over_Z(rng):
    """A 3D point's left and right rectified projections share a row; x_l − x_r = f·B/Z_rect."""
    c = distorted_rig()
    X = np.stack([rng.uniform(-0.5, 0.5, 300), rng.uniform(-0.4, 0.4, 300), rng.uniform(0.8, 3.0, 300)], axis=1)
    ml = forward_rectify_map(c, "left")
    mr = forward_rectify_map(c, "right")
    uv_l = _project("radtan", X, np.zeros(3), np.zeros(3), c.K_left, c.dist_left)
    uv_r = _project("radtan", X, cv2.Rodrigues(c.R)[0], c.T, c.K_right, c.dist_right)
    ok = (uv_l.min(1) > 2) & (uv_r.min(1) > 2) & (uv_l[:, 0] < 343) & (uv_r[:, 0] < 343) & \
         (uv_l[:, 1] < 257) & (uv_r[:, 1] < 257)

    def bilinear(m, uv):
        return np.stack([cv2.remap(m[..., k], uv[:, :1].astype(np.float32), uv[:, 1:].astype(np.float32),
                                   cv2.INTER_LINEAR).ravel() for k in range(2)], axis=1)

    rl, rr = bilinear(ml, uv_l[ok]), bilinear(mr, uv_r[ok])
    np.testing.assert_allclose(rl[:, 1], rr[:, 1], atol=0.05)
    z_rect = (c.R1 @ X[ok].T)[2]
    np.testing.assert_allclose(rl[:, 0] - rr[:, 0], c.focal_px * c.baseline_m / z_rect, atol=0.05)


def test_ideal_calibration_is_identity(slanted_pair):
    left, _, _ = slanted_pair
    rect = EventRectifier(StereoCalibration.ideal(), "left")
    out, n_dropped = rect.rectify(left)
    assert n_dropped == 0 and out is left  # identity table: no copy
    # the kernel on the identity table gives the same events
    np.testing.assert_array_equal(remap_events_reference(left.events, rect.table, 346), left.events)


def test_shift_map_drops_and_counts_exactly():
    h, w = 6, 10
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    rect = EventRectifier.from_map(np.stack([xx + 3.0, yy - 1.0], axis=-1))
    s = _stream(np.array([0, 6, 7, 9, 2, 2]), np.array([1, 1, 1, 1, 0, 5]), width=w, height=h,
                t=np.array([1, 2, 3, 4, 5, 6]), p=np.array([1, 0, 1, 0, 1, 0]))
    out, n_dropped = rect.rectify(s)
    # x + 3 ≥ 10 leaves (x = 7, 9); y − 1 < 0 leaves (y = 0)
    assert n_dropped == 3
    np.testing.assert_array_equal(out.x, [3, 9, 5])
    np.testing.assert_array_equal(out.y, [0, 0, 4])
    np.testing.assert_array_equal(out.t, [1, 2, 6])
    np.testing.assert_array_equal(out.p, [1, 0, 0])


def test_rounding_is_half_up_and_nonfinite_drops():
    m = np.zeros((1, 4, 2), dtype=np.float32)
    m[0, :, 0] = [0.49, 0.5, 2.5, np.nan]
    table = pack_table(m, 4, 1)
    np.testing.assert_array_equal(table & 0xFFFF, [0, 1, 3, 0xFFFF])
    assert table[3] == -1


def test_strong_distortion_drops_only_pixels_outside():
    c = distorted_rig(alpha=0.0)
    rect = EventRectifier(c, "left")
    yy, xx = np.mgrid[0:260, 0:346]
    s = _stream(xx.ravel(), yy.ravel(), t=np.zeros(xx.size, dtype=np.int64))
    out, n_dropped = rect.rectify(s)
    m = rect.rectify_map.reshape(-1, 2).astype(np.float64)
    outside = (np.floor(m[:, 0] + 0.5) < 0) | (np.floor(m[:, 0] + 0.5) >= 346) | \
              (np.floor(m[:, 1] + 0.5) < 0) | (np.floor(m[:, 1] + 0.5) >= 260)
    assert n_dropped == int(outside.sum()) > 0 and len(out) + n_dropped == len(s)


def test_kernel_matches_reference_and_input_untouched(rng):
    c = distorted_rig()
    rect = EventRectifier(c, "right")
    n = 20_000
    s = _stream(rng.integers(0, 346, n), rng.integers(0, 260, n), t=np.sort(rng.integers(0, 10**6, n)),
                p=rng.integers(0, 2, n))
    before = s.events.copy()
    out, n_dropped = rect.rectify(s)
    ref = remap_events_reference(s.events, rect.table, 346)
    assert out.events.dtype == EVENT_DTYPE
    np.testing.assert_array_equal(out.events, ref)
    assert n_dropped == n - len(ref)
    np.testing.assert_array_equal(s.events, before)
    assert not out.events.flags.writeable


def test_empty_stream():
    out, n_dropped = EventRectifier(distorted_rig(), "left").rectify(EventStream.empty(346, 260))
    assert len(out) == 0 and n_dropped == 0 and out.shape == (260, 346)


def test_wrong_inputs():
    rect = EventRectifier(StereoCalibration.ideal(), "left")
    with pytest.raises(CalibrationError, match="does not match"):
        rect.rectify(EventStream.empty(640, 480))
    with pytest.raises(CalibrationError, match="EventStream"):
        rect.rectify(np.zeros(3))
    with pytest.raises(CalibrationError, match="'left' or 'right'"):
        EventRectifier(StereoCalibration.ideal(), "middle")
    with pytest.raises(ValueError, match=r"\(H, W, 2\)"):
        EventRectifier.from_map(np.zeros((4, 4, 3), dtype=np.float32))


def test_rectify_map_h5_round_trip(tmp_path):
    c = distorted_rig()
    m = forward_rectify_map(c, "left")
    path = tmp_path / "rectify_map.h5"
    write_rectify_map_h5(path, m)
    import h5py

    with h5py.File(path) as f:
        assert f["rectify_map"].shape == (260, 346, 2) and f["rectify_map"].dtype == np.float32
    back = read_rectify_map_h5(path)
    np.testing.assert_array_equal(back, m)
    np.testing.assert_array_equal(EventRectifier.from_map(back).table, EventRectifier(c, "left").table)
    with h5py.File(tmp_path / "other.h5", "w") as f:
        f["x"] = np.zeros(3)
    with pytest.raises(CalibrationError, match="missing dataset 'rectify_map'"):
        read_rectify_map_h5(tmp_path / "other.h5")


def test_matches_dv_processing_stereo_geometry(tmp_path):
    """dv-processing's own rectification of the same calibration lands on the same rounded pixels."""
    dv = pytest.importorskip("dv_processing")
    c = distorted_rig()
    path = tmp_path / "calib.json"
    _write_dv_json(dv, c, path)
    back = StereoCalibration.from_dv_calibration(path)
    cs = dv.camera.CalibrationSet.LoadFromFile(str(path))
    geo = dv.camera.StereoGeometry(cs.getCameraCalibration("C0"), cs.getCameraCalibration("C1"))
    for side, pos in (("left", geo.CameraPosition.LEFT), ("right", geo.CameraPosition.RIGHT)):
        m = EventRectifier(back, side).rectify_map
        for x, y in [(40, 40), (173, 130), (300, 200), (100, 220), (250, 60)]:
            ref = geo.remapPoint(pos, np.array([x, y], dtype=np.int32))
            assert ref is not None
            np.testing.assert_allclose(m[y, x], np.ravel(ref), atol=0.51)


def _write_dv_json(dv, c, path):
    """Write ``c`` with dv-processing's own CalibrationSet API (M = transformation from C0 to the camera)."""
    M = np.eye(4, dtype=np.float32)
    M[:3, :3], M[:3, 3] = c.R, c.T
    cams = []
    for i, (K, d, pos, tr) in enumerate(((c.K_left, c.dist_left, "left", np.eye(4, dtype=np.float32)),
                                         (c.K_right, c.dist_right, "right", M))):
        cams.append(dv.camera.calibrations.CameraCalibration(
            f"DAVIS346_{i:08d}", pos, i == 0, c.size, (float(K[0, 2]), float(K[1, 2])),
            (float(K[0, 0]), float(K[1, 1])), [float(v) for v in d],
            dv.camera.DistortionModel.RADIAL_TANGENTIAL, dv.kinematics.Transformationf(0, tr), None))
    cs = dv.camera.CalibrationSet()
    for cam in cams:
        cs.addCameraCalibration(cam)
    cs.writeToFile(str(path))


def test_stereo_rectifier_events_of_3d_points(rng):
    """Raw events of 3D points in both cameras → rectified pair on one row with x_l − x_r = f·B/Z (±1 px)."""
    c = distorted_rig()
    X = np.stack([rng.uniform(-0.4, 0.4, 500), rng.uniform(-0.3, 0.3, 500), rng.uniform(0.8, 3.0, 500)], axis=1)
    uv_l = np.rint(_project("radtan", X, np.zeros(3), np.zeros(3), c.K_left, c.dist_left)).astype(int)
    uv_r = np.rint(_project("radtan", X, cv2.Rodrigues(c.R)[0], c.T, c.K_right, c.dist_right)).astype(int)
    ok = (uv_l.min(1) >= 0) & (uv_r.min(1) >= 0) & (uv_l[:, 0] < 346) & (uv_r[:, 0] < 346) & \
         (uv_l[:, 1] < 260) & (uv_r[:, 1] < 260)
    sr = StereoRectifier(c)
    t = np.arange(ok.sum())
    left, right, dropped = sr.rectify(_stream(uv_l[ok, 0], uv_l[ok, 1], t=t), _stream(uv_r[ok, 0], uv_r[ok, 1], t=t))
    assert set(dropped) == {"left", "right"}
    # match events through their (unique) timestamps
    common, il, ir = np.intersect1d(left.t, right.t, return_indices=True)
    assert len(common) > 0.8 * ok.sum()
    z_rect = (c.R1 @ X[ok][common].T)[2]
    disp = left.x[il].astype(float) - right.x[ir].astype(float)
    err = np.abs(disp - c.focal_px * c.baseline_m / z_rect)
    assert err.max() <= 2.0 and err.mean() < 0.8
    assert np.abs(left.y[il].astype(int) - right.y[ir].astype(int)).max() <= 1
    assert sr.calibration.is_rectified and sr.calibration.baseline_m == pytest.approx(c.baseline_m)
