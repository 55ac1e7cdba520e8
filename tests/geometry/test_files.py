"""Calibration files: DSEC cam_to_cam.yaml round trip and chaining, Kalibr camchain, DV JSON/XML."""

import cv2
import numpy as np
import pytest
import yaml

from hybridstereo.geometry import CalibrationError, StereoCalibration

from .test_calibration import distorted_rig
from .test_rectify import _write_dv_json


@pytest.mark.parametrize("model", ["radtan", "equidistant"])
def test_cam_to_cam_round_trip(tmp_path, model):
    c = distorted_rig(model)
    path = tmp_path / "cam_to_cam.yaml"
    c.to_yaml(path)
    text = path.read_text()
    assert text.startswith("# hybridstereo") and "cam0 = left" in text
    assert "&id" not in text and "*id" not in text  # the shared resolution is written out, no YAML anchors
    assert text.count("resolution: [346, 260]") == 4
    doc = yaml.safe_load(text)
    assert set(doc) == {"intrinsics", "extrinsics", "disparity_to_depth"}
    assert set(doc["intrinsics"]) == {"cam0", "cam1", "camRect0", "camRect1"}
    assert doc["intrinsics"]["cam0"]["camera_matrix"] == [330.0, 331.0, 170.0, 128.0]
    assert doc["intrinsics"]["cam0"]["resolution"] == [346, 260]
    assert doc["intrinsics"]["cam0"]["distortion_model"] == ("plumb_bob" if model == "radtan" else "equidistant")
    np.testing.assert_array_equal(np.array(doc["extrinsics"]["T_10"])[:3, 3], c.T)
    np.testing.assert_array_equal(doc["disparity_to_depth"]["cams_01"], c.Q)
    back = StereoCalibration.from_yaml(path)
    assert back.allclose(c, rtol=0, atol=1e-12)  # P2[0, 3] is rebuilt as fx · (R_rect1 · T)[0]


def test_cam_to_cam_without_rectification_is_computed(tmp_path):
    c = distorted_rig()
    path = tmp_path / "cam_to_cam.yaml"
    c.to_yaml(path)
    doc = yaml.safe_load(path.read_text())
    for k in ("camRect0", "camRect1"):
        del doc["intrinsics"][k]
    del doc["disparity_to_depth"]
    path.write_text(yaml.safe_dump(doc))
    assert StereoCalibration.from_yaml(path).allclose(c, atol=1e-9)


def test_cam_to_cam_keeps_stored_rectification(tmp_path):
    """A file's own rectification (here: DSEC-style, Q absent) is used as stored, not recomputed."""
    c = distorted_rig().replace(alpha=1.0)
    path = tmp_path / "cam_to_cam.yaml"
    c.to_yaml(path)
    doc = yaml.safe_load(path.read_text())
    del doc["disparity_to_depth"]
    path.write_text(yaml.safe_dump(doc))
    back = StereoCalibration.from_yaml(path)
    assert back.alpha == 0.0  # the default, yet the stored alpha = 1 rectification is kept
    np.testing.assert_allclose(back.P1, c.P1, atol=1e-12)
    np.testing.assert_allclose(back.P2, c.P2, atol=1e-9)
    np.testing.assert_allclose(back.Q, c.Q, atol=1e-9)


def test_dsec_four_camera_chain(tmp_path):
    """DSEC numbers cam0 (left events), cam1/cam2 (frames), cam3 (right events): T_30 = T_32·T_21·T_10."""
    rng = np.random.default_rng(3)
    Ts = []
    for _ in range(3):
        T = np.eye(4)
        T[:3, :3] = cv2.Rodrigues(rng.normal(0, 0.01, 3))[0]
        T[:3, 3] = [-0.02, rng.normal(0, 0.001), rng.normal(0, 0.001)]
        Ts.append(T)
    cam = {"camera_matrix": [560.0, 560.0, 320.0, 240.0], "distortion_coeffs": [-0.1, 0.05, 0.0, 0.0],
           "distortion_model": "plumb_bob", "resolution": [640, 480]}
    doc = {"intrinsics": {f"cam{i}": dict(cam) for i in range(4)},
           "extrinsics": {"T_10": Ts[0].tolist(), "T_21": Ts[1].tolist(), "T_32": Ts[2].tolist()}}
    path = tmp_path / "cam_to_cam.yaml"
    path.write_text(yaml.safe_dump(doc))
    c = StereoCalibration.from_yaml(path, left="cam0", right="cam3")
    T30 = Ts[2] @ Ts[1] @ Ts[0]
    np.testing.assert_allclose(c.R, T30[:3, :3], atol=1e-12)
    np.testing.assert_allclose(c.T, T30[:3, 3], atol=1e-12)
    assert c.size == (640, 480)
    with pytest.raises(CalibrationError, match="lower index"):
        StereoCalibration.from_yaml(path, left="cam3", right="cam0")


@pytest.mark.parametrize(
    "edit, message",
    [
        (lambda d: d.pop("intrinsics"), "missing field 'intrinsics'"),
        (lambda d: d["intrinsics"]["cam1"].pop("camera_matrix"), r"intrinsics.cam1: missing field 'camera_matrix'"),
        (lambda d: d["intrinsics"]["cam0"].update(camera_matrix=[1, 2, 3]), r"\[fx, fy, cx, cy\]"),
        (lambda d: d["intrinsics"]["cam0"].update(distortion_model="fov"), "unknown distortion model"),
        (lambda d: d["intrinsics"]["cam1"].update(resolution=[640, 480]), "different resolutions"),
        (lambda d: d["extrinsics"].pop("T_10"), "missing field 'T_10'"),
    ],
)
def test_cam_to_cam_errors_name_file_and_field(tmp_path, edit, message):
    path = tmp_path / "cam_to_cam.yaml"
    distorted_rig().to_yaml(path)
    doc = yaml.safe_load(path.read_text())
    edit(doc)
    path.write_text(yaml.safe_dump(doc))
    with pytest.raises(CalibrationError, match=message) as info:
        StereoCalibration.from_yaml(path)
    assert str(path) in str(info.value)


def test_unreadable_files(tmp_path):
    with pytest.raises(CalibrationError, match="cannot read"):
        StereoCalibration.from_yaml(tmp_path / "missing.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("- just\n- a list\n")
    with pytest.raises(CalibrationError, match="mapping"):
        StereoCalibration.from_yaml(bad)


KALIBR = """\
cam0:
  camera_model: pinhole
  distortion_coeffs: [-0.30, 0.10, 0.001, -0.002]
  distortion_model: {model}
  intrinsics: [330.0, 331.0, 170.0, 128.0]
  resolution: [346, 260]
  rostopic: /davis_left/image_raw
cam1:
  T_cn_cnm1:
  - [0.9997875, -0.0050996, -0.0199733, -0.06]
  - [0.0048996, 0.9999375, -0.0100491, 0.001]
  - [0.0200232, 0.0099491, 0.9997500, 0.002]
  - [0.0, 0.0, 0.0, 1.0]
  cam_overlaps: [0]
  camera_model: pinhole
  distortion_coeffs: [-0.28, 0.09, 0.0, 0.001]
  distortion_model: {model}
  intrinsics: [327.0, 328.5, 175.0, 133.0]
  resolution: [346, 260]
  rostopic: /davis_right/image_raw
"""


@pytest.mark.parametrize("model", ["radtan", "equidistant"])
def test_kalibr_camchain(tmp_path, model):
    path = tmp_path / "camchain.yaml"
    path.write_text(KALIBR.format(model=model))
    c = StereoCalibration.from_kalibr(path)
    assert c.distortion_model == model and c.size == (346, 260)
    np.testing.assert_array_equal(c.K_left, [[330, 0, 170], [0, 331, 128], [0, 0, 1]])
    np.testing.assert_array_equal(c.K_right, [[327, 0, 175], [0, 328.5, 133], [0, 0, 1]])
    np.testing.assert_array_equal(c.dist_right, [-0.28, 0.09, 0.0, 0.001])
    np.testing.assert_array_equal(c.T, [-0.06, 0.001, 0.002])
    np.testing.assert_allclose(c.R, cv2.Rodrigues(np.array([0.01, -0.02, 0.005]))[0], atol=1e-6)
    assert c.baseline_m == pytest.approx(np.linalg.norm(c.T))


def test_kalibr_errors(tmp_path):
    path = tmp_path / "camchain.yaml"
    path.write_text(KALIBR.format(model="radtan").replace("camera_model: pinhole\n  distortion_coeffs: [-0.28",
                                                          "camera_model: omni\n  distortion_coeffs: [-0.28"))
    with pytest.raises(CalibrationError, match="only 'pinhole'"):
        StereoCalibration.from_kalibr(path)
    path.write_text(KALIBR.format(model="radtan").replace("  T_cn_cnm1:", "  T_other:"))
    with pytest.raises(CalibrationError, match="missing field 'T_cn_cnm1'"):
        StereoCalibration.from_kalibr(path)


def test_dv_processing_json(tmp_path):
    dv = pytest.importorskip("dv_processing")
    c = distorted_rig()
    path = tmp_path / "calibration.json"
    _write_dv_json(dv, c, path)
    back = StereoCalibration.from_dv_calibration(path)
    # dv stores float32
    np.testing.assert_allclose(back.K_left, c.K_left, rtol=1e-6)
    np.testing.assert_allclose(back.K_right, c.K_right, rtol=1e-6)
    np.testing.assert_allclose(back.dist_left, c.dist_left, atol=1e-7)
    np.testing.assert_allclose(back.R, c.R, atol=1e-6)
    np.testing.assert_allclose(back.T, c.T, atol=1e-7)
    # pick cameras by name, key or position, and swapped they are refused (right is on the left)
    by_name = StereoCalibration.from_dv_calibration(path, left="DAVIS346_00000000", right="C1")
    assert by_name.allclose(back)
    with pytest.raises(CalibrationError, match="swap"):
        StereoCalibration.from_dv_calibration(path, left="right", right="left")
    with pytest.raises(CalibrationError, match="no camera named"):
        StereoCalibration.from_dv_calibration(path, left="C7")


def test_dv_stereo_xml_matches_dv_processing(tmp_path):
    """DV's stereo XML (OpenCV FileStorage); dv-processing reads the same file to the same R, T."""
    c = distorted_rig()
    path = tmp_path / "stereo.xml"
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    for name, K, d in (("DAVIS346_L", c.K_left, c.dist_left), ("DAVIS346_R", c.K_right, c.dist_right)):
        fs.startWriteStruct(name, cv2.FILE_NODE_MAP)
        fs.write("camera_matrix", K)
        fs.write("distortion_coefficients", d.reshape(1, -1))
        fs.write("image_width", 346)
        fs.write("image_height", 260)
        fs.endWriteStruct()
    fs.write("R", c.R)
    fs.write("T", c.T.reshape(3, 1))
    fs.write("E", np.eye(3))
    fs.write("F", np.eye(3))
    fs.write("type", "stereo")
    fs.write("use_fisheye_model", 0)
    fs.release()
    back = StereoCalibration.from_dv_calibration(path)
    assert back.allclose(c, atol=1e-12)
    dv = pytest.importorskip("dv_processing")
    cs = dv.camera.CalibrationSet.LoadFromFile(str(path))
    json_path = tmp_path / "converted.json"
    cs.writeToFile(str(json_path))
    via_dv = StereoCalibration.from_dv_calibration(json_path)
    np.testing.assert_allclose(via_dv.R, c.R, atol=1e-6)
    np.testing.assert_allclose(via_dv.T, c.T, atol=1e-7)


def test_dv_file_errors(tmp_path):
    one = tmp_path / "mono.xml"
    fs = cv2.FileStorage(str(one), cv2.FILE_STORAGE_WRITE)
    fs.startWriteStruct("DAVIS346_L", cv2.FILE_NODE_MAP)
    fs.write("camera_matrix", np.eye(3))
    fs.write("distortion_coefficients", np.zeros((1, 5)))
    fs.write("image_width", 346)
    fs.write("image_height", 260)
    fs.endWriteStruct()
    fs.release()
    with pytest.raises(CalibrationError, match="needs two cameras, found 1"):
        StereoCalibration.from_dv_calibration(one)
    junk = tmp_path / "junk.json"
    junk.write_text("{not json")
    with pytest.raises(CalibrationError, match="not valid JSON"):
        StereoCalibration.from_dv_calibration(junk)
