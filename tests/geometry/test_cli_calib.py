"""``hybridstereo calib``: converts a Kalibr camchain to cam_to_cam.yaml and writes the forward maps."""

import argparse

import numpy as np
import pytest

from hybridstereo.cli import _calib
from hybridstereo.geometry import EventRectifier, StereoCalibration, read_rectify_map_h5

from .test_files import KALIBR


def run_cli(argv):
    parser = argparse.ArgumentParser(prog="hybridstereo")
    _calib.register(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(argv)
    return args.func(args)


def test_kalibr_to_dsec_layout(tmp_path, capsys):
    src = tmp_path / "camchain.yaml"
    src.write_text(KALIBR.format(model="radtan"))
    out = tmp_path / "calibration"
    assert run_cli(["calib", str(src), "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "(kalibr)" in printed and "baseline" in printed
    expected = StereoCalibration.from_kalibr(src)
    assert StereoCalibration.from_yaml(out / "cam_to_cam.yaml").allclose(expected, atol=1e-12)
    for side in ("left", "right"):
        m = read_rectify_map_h5(out / f"rectify_map_{side}.h5")
        np.testing.assert_array_equal(m, EventRectifier(expected, side).rectify_map)


def test_format_detection_and_no_maps(tmp_path):
    src = tmp_path / "cam_to_cam.yaml"
    StereoCalibration.ideal().to_yaml(src)
    assert _calib.detect_format(src) == "dsec"
    assert _calib.detect_format(tmp_path / "x.json") == "dv"
    out = tmp_path / "o"
    assert run_cli(["calib", str(src), "--out", str(out), "--no-maps"]) == 0
    assert (out / "cam_to_cam.yaml").exists() and not (out / "rectify_map_left.h5").exists()
    with pytest.raises(SystemExit):
        run_cli(["calib", str(src)])  # --out is required
