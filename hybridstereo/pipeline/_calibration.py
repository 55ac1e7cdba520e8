"""Read any stereo calibration ``geometry`` knows, and the camera names it stores."""

from __future__ import annotations

import json
from pathlib import Path
from xml.etree import ElementTree

from ..geometry import CalibrationError, StereoCalibration

#: Calibration formats :func:`read_calibration` reads.
CALIBRATION_FORMATS = ("dsec", "kalibr", "dv")


def calibration_format(path) -> str:
    """``"dv"`` for dv-processing JSON / DV XML, ``"dsec"`` for a YAML with ``intrinsics``, else ``"kalibr"``."""
    import yaml

    p = Path(path)
    if not p.is_file():
        raise CalibrationError(f"{p}: no such calibration file")
    if p.suffix.lower() in (".json", ".xml"):
        return "dv"
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise CalibrationError(f"{p}: cannot read calibration file ({exc})") from None
    if text.lstrip().startswith(("{", "<")):
        return "dv"
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise CalibrationError(f"{p}: not a YAML, JSON or XML calibration file ({' '.join(str(exc).split())})") from None
    if not isinstance(data, dict):
        raise CalibrationError(f"{p}: expected a mapping of cameras (DSEC cam_to_cam.yaml or Kalibr camchain)")
    return "dsec" if "intrinsics" in data else "kalibr"


def calibration_camera_names(path) -> tuple[str | None, str | None]:
    """Names of the left and right cameras a DV calibration stores (``(None, None)`` for YAML files).

    dv-processing JSON: the cameras whose ``position`` is left/right, else the first two, by
    ``name`` (e.g. ``DAVIS346_00000499``); DV's XML: the first two camera nodes' tags.
    """
    p = Path(path)
    if calibration_format(p) != "dv":
        return None, None
    text = p.read_text(encoding="utf-8")
    try:
        if text.lstrip().startswith("{"):
            cams = json.loads(text).get("cameras", {})
            entries = [(str(c.get("name", k)), str(c.get("position", "")).lower()) for k, c in cams.items()]
            by_pos = {pos: name for name, pos in entries if pos in ("left", "right")}
            names = [n for n, _ in entries]
            left = by_pos.get("left", names[0] if names else None)
            right = by_pos.get("right", names[1] if len(names) > 1 else None)
            return left, right
        root = ElementTree.fromstring(text)
    except (ValueError, AttributeError, ElementTree.ParseError):
        return None, None  # read_calibration reports the problem
    tags = [node.tag for node in root if node.find("camera_matrix") is not None]
    return (tags[0] if tags else None), (tags[1] if len(tags) > 1 else None)


def read_calibration(path, *, left: str | None = None, right: str | None = None) -> tuple[StereoCalibration, dict]:
    """A stereo calibration from a DSEC ``cam_to_cam.yaml``, a Kalibr camchain or a DV file.

    Parameters
    ----------
    path : path-like
    left, right : str, optional
        Cameras of the file (DV: key ``C0``, name or position; YAML: ``cam0``, ``cam1``, ...);
        default: the file's left/right (DV positions, else the first two; YAML ``cam0``/``cam1``).

    Returns
    -------
    calibration : StereoCalibration
    info : dict
        ``path``, ``format`` and the stored camera names (``left_name``/``right_name``, DV only).

    Raises
    ------
    CalibrationError
        The file is missing, of no known format, or its fields are wrong (the message names them).
    """
    p = Path(path)
    fmt = calibration_format(p)
    if fmt == "dv":
        calibration = StereoCalibration.from_dv_calibration(p, left=left, right=right)
    elif fmt == "dsec":
        calibration = StereoCalibration.from_yaml(p, left=left or "cam0", right=right or "cam1")
    else:
        calibration = StereoCalibration.from_kalibr(p, left=left or "cam0", right=right or "cam1")
    names = calibration_camera_names(p)
    return calibration, {"path": str(p), "format": fmt, "left_name": names[0], "right_name": names[1]}
