"""Disparity and depth from your own stereo event recording: a thin use of :func:`hybridstereo.run`.

    python examples/own_recording.py REC --calibration CALIB --out DIR [--method census_pattern] [--rate 20]

REC is anything :func:`hybridstereo.io.open` reads (an AEDAT4 from DV with serial camera names, a ROS
bag, a DSEC h5, a sequence folder); CALIB is a dv-processing calibration (JSON/XML), a DSEC
``cam_to_cam.yaml`` or a Kalibr camchain. The command line does the same::

    hybridstereo run REC --calibration CALIB --out DIR --method census_pattern --rate 20

Without a recording of your own::

    python examples/own_recording.py --make-sample out/sample     # simulator → DV-style AEDAT4 + calibration.json
    python examples/own_recording.py out/sample/stereo.aedat4 --calibration out/sample/calibration.json \\
        --out out/own_recording
"""

from __future__ import annotations

import argparse
from pathlib import Path


import hybridstereo as hs

SERIALS = ("DAVIS346_00000499", "DAVIS346_00000500")


def make_sample(out: Path) -> None:
    """Simulate 1 s of the indoor scene; store it as DV does: AEDAT4 by dv-processing, serial names, JSON calibration."""
    from hybridstereo.io.aedat4 import Aedat4Writer
    from hybridstereo.sim import SimulationSettings, simulate_sequence

    result = simulate_sequence(SimulationSettings.from_preset("indoor", duration_s=1.0, seed=0))
    out.mkdir(parents=True, exist_ok=True)
    size = (result.left.width, result.left.height)
    with Aedat4Writer(out / "stereo.aedat4", {SERIALS[0]: size, SERIALS[1]: size}, backend="dv",
                      overwrite=True) as writer:
        writer.append_events(SERIALS[0], result.left)
        writer.append_events(SERIALS[1], result.right)
    result.calibration.to_dv_calibration(out / "calibration.json", names=SERIALS)
    print(f"wrote {out / 'stereo.aedat4'} ({len(result.left)} + {len(result.right)} events) and calibration.json "
          f"(projector at {result.meta.get('projector_frequency_hz')} Hz)")


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("recording", nargs="?", help="stereo recording (AEDAT4, bag, h5, sequence folder)")
    parser.add_argument("--calibration", help="dv-processing JSON/XML, cam_to_cam.yaml or Kalibr camchain")
    parser.add_argument("--out", default="out/own_recording")
    parser.add_argument("--method", default="census_pattern", help="a method of hybridstereo.evaluation, or auto")
    parser.add_argument("--rate", type=float, default=20.0, help="depth maps per second")
    parser.add_argument("--f-mod", type=float, default=None, help="projector frequency (Hz) if known")
    parser.add_argument("--max-depth-m", type=float, default=4.0, help="colour range of the depth maps (m)")
    parser.add_argument("--make-sample", metavar="DIR", help="write a simulated DV-style recording + calibration")
    args = parser.parse_args(argv)
    if args.make_sample:
        make_sample(Path(args.make_sample))
    elif args.recording:
        result = hs.run(args.recording, args.out, calibration=args.calibration, method=args.method,
                        rate_hz=args.rate, f_mod_hz=args.f_mod, max_depth_m=args.max_depth_m, overwrite=True)
        print(f"see {result['run_json']} and the figures, depth and video beside it")
    else:
        parser.error("give RECORDING (and --calibration), or --make-sample DIR")


if __name__ == "__main__":
    main()
