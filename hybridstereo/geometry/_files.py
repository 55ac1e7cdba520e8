"""Calibration files: DSEC ``cam_to_cam.yaml``, Kalibr camchain, DV / dv-processing.

DSEC-style ``cam_to_cam.yaml`` as written here (left = ``cam0``, right = ``cam1``)::

    intrinsics:
      cam0: {camera_matrix: [fx, fy, cx, cy], distortion_coeffs: [...],
             distortion_model: plumb_bob | equidistant, resolution: [w, h]}
      cam1: {...}
      camRect0: {camera_matrix: [fx, fy, cx, cy], resolution: [w, h]}
      camRect1: {...}
    extrinsics:
      T_10: 4x4    # X_cam1 = T_10 · X_cam0 (metres)
      R_rect0: 3x3 # rectifying rotation of cam0 (OpenCV R1)
      R_rect1: 3x3 # rectifying rotation of cam1 (OpenCV R2)
    disparity_to_depth:
      cams_01: 4x4 # OpenCV Q of the pair
"""

from __future__ import annotations

import json
import re
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from .._atomic import atomic_output
from ._calibration import StereoCalibration, canonical_distortion_model, q_from_projections
from ._errors import CalibrationError


def _load_yaml(path) -> dict:
    import yaml

    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise CalibrationError(f"{p}: cannot read calibration file ({exc})") from exc
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise CalibrationError(f"{p}: not valid YAML ({exc})") from exc
    if not isinstance(data, dict):
        raise CalibrationError(f"{p}: expected a YAML mapping at the top level, found {type(data).__name__}")
    return data


def _get(mapping, key: str, where: str):
    if not isinstance(mapping, dict) or key not in mapping:
        raise CalibrationError(f"{where}: missing field '{key}'")
    return mapping[key]


def _k_from_4(values, where: str) -> np.ndarray:
    v = np.asarray(values, dtype=np.float64).ravel()
    if v.size != 4:
        raise CalibrationError(f"{where}: expected [fx, fy, cx, cy], found {list(np.ravel(values))}")
    return np.array([[v[0], 0.0, v[2]], [0.0, v[1], v[3]], [0.0, 0.0, 1.0]])


def _resolution(values, where: str) -> tuple[int, int]:
    v = list(np.ravel(values))
    if len(v) != 2:
        raise CalibrationError(f"{where}: expected resolution [width, height], found {v}")
    return int(v[0]), int(v[1])


def _cam_index(name: str, where: str) -> int:
    m = re.fullmatch(r"cam(\d+)", name)
    if not m:
        raise CalibrationError(f"{where}: camera names must look like 'cam0', got {name!r}")
    return int(m.group(1))


# ---------------------------------------------------------------------- DSEC cam_to_cam.yaml
def write_dv_calibration(calib: StereoCalibration, path, *, names=("left", "right")) -> None:
    """Write ``calib`` as dv-processing's ``CalibrationSet`` JSON: camera ``names[0]`` (left, the master) at the
    origin, ``names[1]`` with the transformation from the left camera (radial-tangential distortion)."""
    import dv_processing as dv

    to_right = np.eye(4, dtype=np.float32)
    to_right[:3, :3], to_right[:3, 3] = calib.R, calib.T
    cameras = dv.camera.CalibrationSet()
    for i, (K, dist, position, transform) in enumerate(
            ((calib.K_left, calib.dist_left, "left", np.eye(4, dtype=np.float32)),
             (calib.K_right, calib.dist_right, "right", to_right))):
        cameras.addCameraCalibration(dv.camera.calibrations.CameraCalibration(
            names[i], position, i == 0, calib.size, (float(K[0, 2]), float(K[1, 2])), (float(K[0, 0]), float(K[1, 1])),
            [float(v) for v in dist], dv.camera.DistortionModel.RADIAL_TANGENTIAL,
            dv.kinematics.Transformationf(0, transform), None))
    cameras.writeToFile(str(path))


def write_cam_to_cam(calib: StereoCalibration, path) -> None:
    """Write ``calib`` as a DSEC-style ``cam_to_cam.yaml`` (left = cam0, right = cam1)."""
    import yaml

    model = "plumb_bob" if calib.distortion_model == "radtan" else "equidistant"

    def k4(K):
        return [float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2])]

    for name, K in (("K_left", calib.K_left), ("K_right", calib.K_right)):
        if K[0, 1] != 0:
            raise CalibrationError(f"{name}: cam_to_cam.yaml stores [fx, fy, cx, cy] and cannot keep skew {K[0, 1]}")
    T_10 = np.eye(4)
    T_10[:3, :3] = calib.R
    T_10[:3, 3] = calib.T
    res = [calib.width, calib.height]
    doc = {
        "intrinsics": {
            "cam0": {"camera_matrix": k4(calib.K_left), "distortion_coeffs": calib.dist_left.tolist(),
                     "distortion_model": model, "resolution": res},
            "cam1": {"camera_matrix": k4(calib.K_right), "distortion_coeffs": calib.dist_right.tolist(),
                     "distortion_model": model, "resolution": res},
            "camRect0": {"camera_matrix": k4(calib.P1[:, :3]), "resolution": res},
            "camRect1": {"camera_matrix": k4(calib.P2[:, :3]), "resolution": res},
        },
        "extrinsics": {"T_10": T_10.tolist(), "R_rect0": calib.R1.tolist(), "R_rect1": calib.R2.tolist()},
        "disparity_to_depth": {"cams_01": calib.Q.tolist()},
    }
    header = ("# hybridstereo StereoCalibration, DSEC cam_to_cam.yaml layout.\n"
              "# cam0 = left (reference), cam1 = right; X_cam1 = T_10 X_cam0 (metres);\n"
              "# camRect*/R_rect*/cams_01: rectification (OpenCV P1/P2, R1/R2, Q).\n")
    class _PlainDumper(yaml.SafeDumper):  # repeated values (the resolution) written out, not as &id001 anchors
        def ignore_aliases(self, data):
            return True

    text = header + yaml.dump(doc, Dumper=_PlainDumper, default_flow_style=None, sort_keys=True)
    with atomic_output(path, overwrite=True) as tmp:  # replaced whole, never left half-written
        tmp.write_text(text)


def read_cam_to_cam(path, *, left: str = "cam0", right: str = "cam1") -> StereoCalibration:
    """Read a DSEC-style ``cam_to_cam.yaml``; see :meth:`StereoCalibration.from_yaml`."""
    data = _load_yaml(path)
    src = str(path)
    il, ir = _cam_index(left, src), _cam_index(right, src)
    if not il < ir:
        raise CalibrationError(f"{src}: left camera {left!r} must have a lower index than right {right!r}")
    intr = _get(data, "intrinsics", src)
    extr = _get(data, "extrinsics", src)
    cams = {}
    for name in (left, right):
        where = f"{src}: intrinsics.{name}"
        c = _get(intr, name, f"{src}: intrinsics")
        cams[name] = {
            "K": _k_from_4(_get(c, "camera_matrix", where), f"{where}.camera_matrix"),
            "dist": np.asarray(c.get("distortion_coeffs", []), dtype=np.float64),
            "model": canonical_distortion_model(c.get("distortion_model", "plumb_bob"),
                                                source=f"{where}.distortion_model"),
            "res": _resolution(_get(c, "resolution", where), f"{where}.resolution"),
        }
    if cams[left]["res"] != cams[right]["res"]:
        raise CalibrationError(f"{src}: {left} and {right} have different resolutions "
                               f"{cams[left]['res']} and {cams[right]['res']}")
    if cams[left]["model"] != cams[right]["model"]:
        raise CalibrationError(f"{src}: {left} and {right} use different distortion models")
    T = np.eye(4)
    for k in range(il, ir):
        key = f"T_{k + 1}{k}"
        Tk = np.asarray(_get(extr, key, f"{src}: extrinsics"), dtype=np.float64)
        if Tk.shape != (4, 4):
            raise CalibrationError(f"{src}: extrinsics.{key} must be 4x4, found shape {Tk.shape}")
        T = Tk @ T
    width, height = cams[left]["res"]
    kwargs = dict(K_left=cams[left]["K"], dist_left=cams[left]["dist"], K_right=cams[right]["K"],
                  dist_right=cams[right]["dist"], R=T[:3, :3], T=T[:3, 3], width=width, height=height,
                  distortion_model=cams[left]["model"])
    rect_keys = (f"camRect{il}", f"camRect{ir}")
    rot_keys = (f"R_rect{il}", f"R_rect{ir}")
    if all(k in intr for k in rect_keys) and all(k in extr for k in rot_keys):
        K1 = _k_from_4(_get(intr[rect_keys[0]], "camera_matrix", f"{src}: intrinsics.{rect_keys[0]}"),
                       f"{src}: intrinsics.{rect_keys[0]}.camera_matrix")
        K2 = _k_from_4(_get(intr[rect_keys[1]], "camera_matrix", f"{src}: intrinsics.{rect_keys[1]}"),
                       f"{src}: intrinsics.{rect_keys[1]}.camera_matrix")
        R1 = np.asarray(extr[rot_keys[0]], dtype=np.float64)
        R2 = np.asarray(extr[rot_keys[1]], dtype=np.float64)
        if R2.shape != (3, 3):
            raise CalibrationError(f"{src}: extrinsics.{rot_keys[1]} must be 3x3, found shape {R2.shape}")
        tx = float((R2 @ T[:3, 3])[0])
        P1 = np.hstack([K1, np.zeros((3, 1))])
        P2 = np.hstack([K2, np.array([[K2[0, 0] * tx], [0.0], [0.0]])])
        q = data.get("disparity_to_depth", {}) or {}
        Q = np.asarray(q[f"cams_{il}{ir}"], dtype=np.float64) if f"cams_{il}{ir}" in q else q_from_projections(P1, P2)
        kwargs.update(R1=R1, R2=R2, P1=P1, P2=P2, Q=Q)
    try:
        return StereoCalibration(**kwargs)
    except CalibrationError as exc:
        raise CalibrationError(f"{src}: {exc}") from exc


# ---------------------------------------------------------------------- Kalibr camchain
def read_kalibr(path, *, left: str = "cam0", right: str = "cam1", alpha: float = 0.0) -> StereoCalibration:
    """Read a Kalibr camchain YAML.

    Each camera has ``camera_model: pinhole``, ``intrinsics: [fu, fv, pu, pv]``,
    ``distortion_model: radtan | equidistant``, ``distortion_coeffs``,
    ``resolution: [w, h]``; camera n > 0 has ``T_cn_cnm1`` (4x4, X_cn = T · X_cn−1),
    chained from ``left`` to ``right``.
    """
    data = _load_yaml(path)
    src = str(path)
    il, ir = _cam_index(left, src), _cam_index(right, src)
    if not il < ir:
        raise CalibrationError(f"{src}: left camera {left!r} must have a lower index than right {right!r}")
    cams = {}
    for name in (left, right):
        where = f"{src}: {name}"
        c = _get(data, name, src)
        model = str(c.get("camera_model", "pinhole")).lower()
        if model != "pinhole":
            raise CalibrationError(f"{where}.camera_model: only 'pinhole' is supported, found {model!r}")
        cams[name] = {
            "K": _k_from_4(_get(c, "intrinsics", where), f"{where}.intrinsics"),
            "dist": np.asarray(_get(c, "distortion_coeffs", where), dtype=np.float64),
            "model": canonical_distortion_model(_get(c, "distortion_model", where), source=f"{where}.distortion_model"),
            "res": _resolution(_get(c, "resolution", where), f"{where}.resolution"),
        }
    if cams[left]["res"] != cams[right]["res"]:
        raise CalibrationError(f"{src}: {left} and {right} have different resolutions")
    if cams[left]["model"] != cams[right]["model"]:
        raise CalibrationError(f"{src}: {left} and {right} use different distortion models")
    T = np.eye(4)
    for k in range(il + 1, ir + 1):
        Tk = np.asarray(_get(_get(data, f"cam{k}", src), "T_cn_cnm1", f"{src}: cam{k}"), dtype=np.float64)
        if Tk.shape != (4, 4):
            raise CalibrationError(f"{src}: cam{k}.T_cn_cnm1 must be 4x4, found shape {Tk.shape}")
        T = Tk @ T
    width, height = cams[left]["res"]
    try:
        return StereoCalibration(K_left=cams[left]["K"], dist_left=cams[left]["dist"], K_right=cams[right]["K"],
                                 dist_right=cams[right]["dist"], R=T[:3, :3], T=T[:3, 3], width=width,
                                 height=height, distortion_model=cams[left]["model"], alpha=alpha)
    except CalibrationError as exc:
        raise CalibrationError(f"{src}: {exc}") from exc


# ---------------------------------------------------------------------- DV / dv-processing
def _dv_json_cameras(data: dict, src: str) -> list[dict]:
    cams = _get(data, "cameras", src)
    out = []
    for key, c in cams.items():
        where = f"{src}: cameras.{key}"
        tr = np.asarray(_get(c, "transformationToC0", where), dtype=np.float64)
        if tr.size != 16:
            raise CalibrationError(f"{where}.transformationToC0: expected 16 values, found {tr.size}")
        fx, fy = np.asarray(_get(c, "focalLength", where), dtype=np.float64)
        cx, cy = np.asarray(_get(c, "principalPoint", where), dtype=np.float64)
        model = str(_get(c, "distortionModel", where))
        out.append({
            "key": key, "name": str(c.get("name", key)), "position": str(c.get("position", "")).lower(),
            "K": np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]]),
            "dist": np.asarray(c.get("distortionCoefficients", []), dtype=np.float64),
            "model": canonical_distortion_model(model.replace("radialTangential", "radial_tangential"),
                                                source=f"{where}.distortionModel"),
            "res": _resolution(np.asarray(_get(c, "resolution", where), dtype=np.float64).astype(int),
                               f"{where}.resolution"),
            "from_c0": tr.reshape(4, 4),
        })
    return out


def _xml_matrix(node: ET.Element, where: str) -> np.ndarray:
    rows, cols, data = node.find("rows"), node.find("cols"), node.find("data")
    if rows is None or cols is None or data is None:
        raise CalibrationError(f"{where}: expected an opencv-matrix with rows, cols and data")
    values = np.array(data.text.split(), dtype=np.float64)
    shape = (int(rows.text), int(cols.text))
    if values.size != shape[0] * shape[1]:
        raise CalibrationError(f"{where}: {values.size} values for a {shape[0]}x{shape[1]} matrix")
    return values.reshape(shape)


def _dv_xml_cameras(root: ET.Element, src: str) -> list[dict]:
    fisheye = root.find("use_fisheye_model")
    model_node = root.find("distortion_model")
    if model_node is not None:
        model = canonical_distortion_model(model_node.text.strip().replace("RadialTangential", "radial_tangential"),
                                           source=f"{src}: distortion_model")
    else:
        model = "equidistant" if fisheye is not None and fisheye.text.strip() not in ("0", "false") else "radtan"
    out = []
    for node in root:
        cm = node.find("camera_matrix")
        if cm is None:
            continue
        where = f"{src}: {node.tag}"
        dist_node = node.find("distortion_coefficients")
        if dist_node is None:
            raise CalibrationError(f"{where}: missing field 'distortion_coefficients'")
        w, h = node.find("image_width"), node.find("image_height")
        if w is None or h is None:
            raise CalibrationError(f"{where}: missing field 'image_width'/'image_height'")
        out.append({"key": node.tag, "name": node.tag, "position": "",
                    "K": _xml_matrix(cm, f"{where}.camera_matrix"),
                    "dist": _xml_matrix(dist_node, f"{where}.distortion_coefficients").ravel(),
                    "model": model, "res": (int(w.text), int(h.text)), "from_c0": np.eye(4)})
    if len(out) == 2:
        # DV's stereo XML stores the pair's R, T (OpenCV stereoCalibrate: X_1 = R X_0 + T) at the top level
        rnode, tnode = root.find("R"), root.find("T")
        if rnode is None or tnode is None:
            raise CalibrationError(f"{src}: a stereo calibration needs the top-level fields 'R' and 'T'")
        out[1]["from_c0"][:3, :3] = _xml_matrix(rnode, f"{src}: R")
        out[1]["from_c0"][:3, 3] = _xml_matrix(tnode, f"{src}: T").ravel()
    return out


def read_dv_calibration(path, *, left: str | None = None, right: str | None = None,
                        alpha: float = 0.0) -> StereoCalibration:
    """Read a stereo calibration from DV / dv-processing.

    Accepted files: dv-processing's ``CalibrationSet`` JSON (``cameras.C0/C1`` with
    ``focalLength``, ``principalPoint``, ``distortionCoefficients``, ``distortionModel``,
    ``resolution`` and ``transformationToC0``, 4x4 row-major, which dv-processing
    documents as the "transformation from camera zero to this camera",
    X_Ci = M · X_C0, and uses that way in ``StereoGeometry``), and DV's stereo
    calibration XML (OpenCV FileStorage: one node per camera with ``camera_matrix``,
    ``distortion_coefficients``, ``image_width``, ``image_height``, the first being
    the left camera, and top-level ``R``, ``T`` with X_right = R · X_left + T).

    ``left``/``right`` pick cameras by key (``"C0"``), name (``"DAVIS346_00000499"``)
    or position (``"left"``); by default the cameras whose position is left/right,
    else the first two.
    """
    p = Path(path)
    src = str(p)
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise CalibrationError(f"{p}: cannot read calibration file ({exc})") from exc
    if p.suffix.lower() == ".json" or text.lstrip().startswith("{"):
        try:
            cams = _dv_json_cameras(json.loads(text), src)
        except json.JSONDecodeError as exc:
            raise CalibrationError(f"{src}: not valid JSON ({exc})") from exc
    else:
        try:
            root = ET.fromstring(text)
        except ET.ParseError as exc:
            raise CalibrationError(f"{src}: neither JSON nor XML ({exc})") from exc
        cams = _dv_xml_cameras(root, src)
    if len(cams) < 2:
        raise CalibrationError(f"{src}: a stereo calibration needs two cameras, found {len(cams)}")

    def pick(sel, position, fallback):
        if sel is None:
            by_pos = [c for c in cams if c["position"] == position]
            return by_pos[0] if by_pos else cams[fallback]
        for c in cams:
            if sel in (c["key"], c["name"], c["position"]):
                return c
        raise CalibrationError(f"{src}: no camera named {sel!r}; found {[c['key'] for c in cams]}")

    cl, cr = pick(left, "left", 0), pick(right, "right", 1)
    if cl is cr:
        raise CalibrationError(f"{src}: left and right select the same camera {cl['key']!r}")
    if cl["res"] != cr["res"]:
        raise CalibrationError(f"{src}: cameras {cl['key']} and {cr['key']} have different resolutions")
    if cl["model"] != cr["model"]:
        raise CalibrationError(f"{src}: cameras {cl['key']} and {cr['key']} use different distortion models")
    right_from_left = cr["from_c0"] @ np.linalg.inv(cl["from_c0"])
    width, height = cl["res"]
    try:
        return StereoCalibration(K_left=cl["K"], dist_left=cl["dist"], K_right=cr["K"], dist_right=cr["dist"],
                                 R=right_from_left[:3, :3], T=right_from_left[:3, 3], width=width, height=height,
                                 distortion_model=cl["model"], alpha=alpha)
    except CalibrationError as exc:
        raise CalibrationError(f"{src}: {exc}") from exc
