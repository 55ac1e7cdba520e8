"""``hybridstereo calib``: convert a stereo calibration to our DSEC layout and build rectify maps."""

from __future__ import annotations

import argparse
from pathlib import Path

_FORMATS = ("auto", "dsec", "kalibr", "dv")


def register(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "calib",
        help="read a DSEC / Kalibr / DV calibration, write cam_to_cam.yaml and forward rectify maps",
        description="Read a stereo calibration (DSEC cam_to_cam.yaml, Kalibr camchain YAML, dv-processing JSON "
                    "or DV XML) and write it as OUT/cam_to_cam.yaml (left = cam0, right = cam1), plus the "
                    "forward event-rectification maps OUT/rectify_map_{left,right}.h5 (DSEC layout).",
    )
    p.add_argument("calibration", type=Path, help="input calibration file")
    p.add_argument("--format", choices=_FORMATS, default="auto", help="input format (default: from the file)")
    p.add_argument("--out", type=Path, required=True, help="output folder")
    p.add_argument("--left", default=None, help="left camera (cam0 / C0 / a name); default per format")
    p.add_argument("--right", default=None, help="right camera (cam1, cam3 for DSEC's event pair, C1 ...)")
    p.add_argument("--alpha", type=float, default=0.0,
                   help="stereoRectify free scaling when the rectification is computed (0: no black border)")
    p.add_argument("--no-maps", action="store_true", help="do not write rectify_map_*.h5")
    p.set_defaults(func=run)
    return p


def detect_format(path: Path) -> str:
    """``"dv"`` for .json/.xml, else ``"dsec"`` when the YAML has ``intrinsics``, else ``"kalibr"``."""
    if path.suffix.lower() in (".json", ".xml"):
        return "dv"
    import yaml

    from ..geometry import CalibrationError

    try:
        data = yaml.safe_load(path.read_text())
    except (UnicodeDecodeError, yaml.YAMLError) as exc:
        raise CalibrationError(f"{path}: not a YAML calibration file ({' '.join(str(exc).split())})") from None
    return "dsec" if isinstance(data, dict) and "intrinsics" in data else "kalibr"


def run(args: argparse.Namespace) -> int:
    from ..geometry import EventRectifier, StereoCalibration, write_rectify_map_h5

    fmt = detect_format(args.calibration) if args.format == "auto" else args.format
    if fmt == "dv":
        calib = StereoCalibration.from_dv_calibration(args.calibration, left=args.left, right=args.right,
                                                      alpha=args.alpha)
    else:
        reader = StereoCalibration.from_yaml if fmt == "dsec" else StereoCalibration.from_kalibr
        kw = {"left": args.left or "cam0", "right": args.right or "cam1"}
        if fmt == "kalibr":
            kw["alpha"] = args.alpha
        calib = reader(args.calibration, **kw)
    args.out.mkdir(parents=True, exist_ok=True)
    calib.to_yaml(args.out / "cam_to_cam.yaml")
    print(f"{args.calibration} ({fmt}) -> {args.out / 'cam_to_cam.yaml'}")
    print(f"  {calib.width}x{calib.height} {calib.distortion_model}, rectified focal {calib.focal_px:.3f} px, "
          f"baseline {calib.baseline_m * 1e3:.3f} mm")
    if not args.no_maps:
        for side in ("left", "right"):
            rect = EventRectifier(calib, side)
            path = args.out / f"rectify_map_{side}.h5"
            write_rectify_map_h5(path, rect.rectify_map)
            lost = float((rect.table < 0).mean())
            print(f"  {path}: {lost:.1%} of raw pixels leave the rectified image")
    return 0
