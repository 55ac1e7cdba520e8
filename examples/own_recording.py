"""Disparity and depth from your own stereo event recording.

    python examples/own_recording.py REC --calibration CALIB --out DIR [--method census_pattern]

REC is anything :func:`hybridstereo.io.open` reads (stereo AEDAT4, ROS bag with
/dvs/left|right/events, DSEC-style h5 or sequence folder); CALIB is a DSEC
``cam_to_cam.yaml``, a Kalibr camchain YAML or a dv-processing calibration (JSON/XML).
Events are rectified with forward tables (DESIGN §2), binned at ``--rate-hz`` over
``--window-ms``, matched, and written as PNG panels (events | disparity | depth) plus an
MJPG video. Without a recording of your own::

    python examples/own_recording.py --make-sample out/sample     # simulator → stereo AEDAT4 + calibration
    python examples/own_recording.py out/sample/stereo.aedat4 --calibration out/sample/cam_to_cam.yaml \
        --out out/own_recording
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

import hybridstereo.io as hio
from hybridstereo.evaluation import METHOD_NAMES, make_method
from hybridstereo.geometry import CalibrationError, StereoCalibration, StereoRectifier, disparity_to_depth
from hybridstereo.representations import count_image
from hybridstereo.viz import colorize_disparity, colorize_events, make_panel, save_png


def load_calibration(path: Path) -> StereoCalibration:
    """DSEC cam_to_cam.yaml, Kalibr camchain YAML, or a dv-processing calibration file."""
    if path.suffix in (".json", ".xml"):
        return StereoCalibration.from_dv_calibration(path)
    try:
        return StereoCalibration.from_yaml(path)
    except CalibrationError:
        return StereoCalibration.from_kalibr(path)


def make_sample(out: Path) -> None:
    """Simulate 1 s of the indoor scene and store it as a stereo AEDAT4 file with its calibration."""
    from hybridstereo.io.aedat4 import Aedat4Writer
    from hybridstereo.sim import SimulationSettings, simulate_sequence

    result = simulate_sequence(SimulationSettings.from_preset("indoor", duration_s=1.0, seed=0))
    out.mkdir(parents=True, exist_ok=True)
    size = (result.left.width, result.left.height)
    with Aedat4Writer(out / "stereo.aedat4", {"DAVIS346_LEFT": size, "DAVIS346_RIGHT": size},
                      overwrite=True) as writer:
        writer.append_events("DAVIS346_LEFT", result.left)
        writer.append_events("DAVIS346_RIGHT", result.right)
    result.calibration.to_yaml(out / "cam_to_cam.yaml")
    print(f"wrote {out / 'stereo.aedat4'} ({len(result.left)} + {len(result.right)} events) and cam_to_cam.yaml")


def run(args) -> None:
    recording = hio.open(args.recording)
    calibration = load_calibration(Path(args.calibration))
    rectifier = StereoRectifier(calibration)
    method = make_method(args.method, max_disp=args.max_disp)
    window_us = int(args.window_ms * 1000)
    period_us = int(1e6 / args.rate_hz)
    start_us = int(args.start_s * 1e6) + max(window_us, method.num_bins * window_us)
    end_us = int(recording.events("left").t[-1]) if args.duration_s is None else \
        start_us + int(args.duration_s * 1e6)
    meta = {"projector_frequency_hz": args.f_mod} if args.f_mod else {}
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    video = None
    for k, t in enumerate(range(start_us, end_us + 1, period_us)):
        first = max(0, t - max(method.num_bins * window_us, window_us + method.history_us))
        left, right, dropped = rectifier.rectify(recording.events("left", first, t),
                                                 recording.events("right", first, t))
        disparity = method.run(left, right, t, window_us, meta)
        depth_m = disparity_to_depth(disparity, focal_px=calibration.focal_px, baseline_m=calibration.baseline_m)
        panel = make_panel([
            {"image": colorize_events(count_image(left.window(t - window_us, t))), "title": f"events t={t / 1e6:.3f} s"},
            {"image": colorize_disparity(disparity, max_disp=args.max_disp), "title": f"disparity ({args.method})"},
            {"image": colorize_disparity(depth_m, max_disp=args.max_depth_m),
             "title": f"depth (0-{args.max_depth_m:g} m)"},
        ])
        save_png(out / f"{k:06d}.png", panel)
        np.save(out / f"{k:06d}_depth_m.npy", depth_m.astype(np.float32))
        if video is None:
            import cv2

            video = cv2.VideoWriter(str(out / "depth.avi"), cv2.VideoWriter_fourcc(*"MJPG"), args.rate_hz,
                                    (panel.shape[1], panel.shape[0]))
        video.write(np.ascontiguousarray(panel[..., ::-1]))
        valid = np.isfinite(depth_m)
        print(f"t={t / 1e6:.3f} s: {valid.mean():.1%} of pixels answered, median depth "
              f"{np.nanmedian(depth_m) if valid.any() else float('nan'):.2f} m, "
              f"dropped by rectification {dropped['left']}/{dropped['right']}")
    if video is not None:
        video.release()
    print(f"wrote PNGs, depth .npy files and depth.avi to {out}")


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("recording", nargs="?", help="stereo recording (AEDAT4, bag, h5, sequence folder)")
    parser.add_argument("--calibration", help="cam_to_cam.yaml, Kalibr camchain or dv-processing calibration")
    parser.add_argument("--out", default="out/own_recording")
    parser.add_argument("--method", default="census_pattern", choices=METHOD_NAMES)
    parser.add_argument("--max-disp", type=int, default=96, help="classical search range (px)")
    parser.add_argument("--max-depth-m", type=float, default=4.0, help="colour range of the depth maps (m)")
    parser.add_argument("--window-ms", type=float, default=50.0, help="bin length (ms)")
    parser.add_argument("--rate-hz", type=float, default=20.0, help="depth maps per second")
    parser.add_argument("--start-s", type=float, default=0.0)
    parser.add_argument("--duration-s", type=float, default=None)
    parser.add_argument("--f-mod", type=float, default=None, help="projector frequency (Hz) if known")
    parser.add_argument("--make-sample", metavar="DIR", help="write a simulated stereo AEDAT4 + calibration and exit")
    args = parser.parse_args(argv)
    if args.make_sample:
        make_sample(Path(args.make_sample))
    elif args.recording and args.calibration:
        run(args)
    else:
        parser.error("give RECORDING and --calibration, or --make-sample DIR")


if __name__ == "__main__":
    main()
