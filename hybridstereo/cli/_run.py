"""``hybridstereo run``: disparity and depth from a recording or two live cameras, no ground truth needed."""

from __future__ import annotations

from pathlib import Path

from ._args import device, non_negative_int, positive_float, positive_int


def register(subparsers):
    from ..pipeline import DEFAULT_RATE_HZ, OUTPUTS

    methods = "auto," + ",".join(_method_names())
    p = subparsers.add_parser(
        "run", help="depth from a recording or live stream: disparity/depth PNGs, video, run.json",
        description="Compute disparity (and, with a calibration, depth) of a stereo event recording or of two live "
                    "cameras. INPUT: anything `hybridstereo convert` reads (AEDAT4, DSEC h5, ROS bags, sequence "
                    "folders, npy, text) or tcp://HOST:PORT of the left camera's dv-processing network stream with "
                    "INPUT_RIGHT (or --right-url) for the right one. Times are µs on the input's time base; "
                    "run.json gives t_offset_us for absolute time.")
    p.add_argument("input", help="recording, or tcp://HOST:PORT of the live left camera")
    p.add_argument("input_right", nargs="?", default=None, help="tcp://HOST:PORT of the live right camera")
    p.add_argument("--out", required=True, type=Path, help="output folder")
    p.add_argument("--calibration", default=None,
                   help="DSEC cam_to_cam.yaml, Kalibr camchain YAML, dv-processing JSON or DV XML (without it the "
                        "events are taken as rectified and only disparity is written)")
    p.add_argument("--left", default=None, help="left camera: name or serial (default: from names or calibration)")
    p.add_argument("--right", default=None, help="right camera: name or serial")
    p.add_argument("--method", default="auto", help=f"one of {methods} (default auto: the best that keeps up)")
    rate = p.add_mutually_exclusive_group()
    rate.add_argument("--rate", type=positive_float, default=None, metavar="HZ",
                      help=f"outputs per second of input time (default {DEFAULT_RATE_HZ:g})")
    rate.add_argument("--times", type=Path, default=None, metavar="FILE",
                      help="output times, one µs value a line (input time base; '#' starts a comment)")
    p.add_argument("--window-us", type=positive_int, default=None,
                   help="bin length (default: the method's own: training window of a network, 50 ms classical)")
    p.add_argument("--start-us", type=non_negative_int, default=None, help="first output time (µs)")
    p.add_argument("--end-us", type=non_negative_int, default=None, help="last output time (µs)")
    p.add_argument("--f-mod", type=positive_float, default=None, metavar="HZ",
                   help="projector modulation frequency (default: the input's meta, else estimated)")
    p.add_argument("--max-disp", type=positive_int, default=96, help="classical search range in px (default 96)")
    p.add_argument("--max-depth-m", type=positive_float, default=5.0, help="depth colour range in m (default 5)")
    p.add_argument("--rectify", choices=("auto", "yes", "no"), default="auto",
                   help="auto (default): rectify when the calibration says the input is raw")
    p.add_argument("--device", type=device, default="cpu", help="cpu (default), cuda, cuda:N or mps (networks)")
    p.add_argument("--precision", choices=("auto", "fp32", "bf16"), default="auto")
    p.add_argument("--weights", default=None, help="weights file of a learned method (default: the shipped one)")
    p.add_argument("--outputs", default=",".join(OUTPUTS),
                   help=f"comma-separated, from {','.join(OUTPUTS)} (default: all; timestamps.txt and run.json "
                        "are always written)")
    p.add_argument("--figure-every", type=positive_int, default=1, help="figure and video frame every N outputs")
    p.add_argument("--no-skip", action="store_true",
                   help="live input: never skip outputs when processing falls behind (latency then grows)")
    p.add_argument("--overwrite", action="store_true", help="write into a folder that holds a run already")
    p.set_defaults(func=run)
    return p


def _method_names():
    from ..evaluation import METHOD_NAMES

    return METHOD_NAMES


def read_times(path: Path) -> tuple[int, ...]:
    """Output times of a ``--times`` file: one integer µs a line; blank lines and ``#`` comments skipped."""
    from ..pipeline import RunError

    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise RunError(f"--times {path}: cannot read ({exc})") from None
    times = []
    for n, line in enumerate(lines, 1):
        text = line.split("#", 1)[0].strip()
        if not text:
            continue
        try:
            times.append(int(text))
        except ValueError:
            raise RunError(f"--times {path}, line {n}: expected an integer time in µs, got {text!r}") from None
    if not times:
        raise RunError(f"--times {path}: holds no time")
    return tuple(times)


def run(args) -> int:
    import logging

    from ..pipeline import RunError, RunSettings, run as run_pipeline

    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s: %(message)s")
    live = str(args.input).startswith("tcp://")
    if args.input_right is not None and not live:
        raise RunError("INPUT_RIGHT is only for two live sources (tcp://HOST:PORT each)")
    if live and args.input_right is None:
        raise RunError(f"live input {args.input}: give the right camera's tcp://HOST:PORT as INPUT_RIGHT")
    outputs = tuple(o.strip() for o in args.outputs.split(",") if o.strip())
    settings = RunSettings(method=args.method, rate_hz=args.rate,
                           times_us=None if args.times is None else read_times(args.times),
                           window_us=args.window_us, start_us=args.start_us, end_us=args.end_us,
                           f_mod_hz=args.f_mod, max_disp=args.max_disp, max_depth_m=args.max_depth_m,
                           rectify=args.rectify, device=args.device, precision=args.precision, weights=args.weights,
                           outputs=outputs, figure_every=args.figure_every, realtime=not args.no_skip)
    result = run_pipeline(args.input, args.out, calibration=args.calibration, right=args.input_right,
                          settings=settings, left_camera=args.left, right_camera=args.right,
                          overwrite=args.overwrite)
    print(f"wrote {result['outputs']} outputs and {result.get('run_json')}")
    return 0
