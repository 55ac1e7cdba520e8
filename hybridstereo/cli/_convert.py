"""``hybridstereo convert IN OUT``: re-encode a recording, window by window, with a progress bar."""

from __future__ import annotations

import argparse
from pathlib import Path

from ._args import positive_int


def register(subparsers) -> argparse.ArgumentParser:
    from ..io import OUTPUT_FORMATS

    p = subparsers.add_parser(
        "convert",
        help="convert an event recording (AEDAT4, DSEC/MVSEC h5, ROS bag, npy/npz, text, sequence folder)",
        description="Read any recording hybridstereo.io.open understands and write it as a DSEC events.h5 (.h5), "
                    "a sequence folder (OUT without extension), AEDAT4 (.aedat4), ROS1 bag (.bag), ROS2 bag "
                    "(--to ros2), .npz or 't x y p' text (.txt/.csv). Absolute times are kept (text: as a "
                    "'# t_offset_us N' line). OUT is written under a temporary name and renamed when complete; "
                    "an existing OUT is replaced only with --overwrite.",
    )
    p.add_argument("input", type=Path, help="input file or folder")
    p.add_argument("output", type=Path, help="output file or folder")
    p.add_argument("--to", choices=OUTPUT_FORMATS, default=None, help="output format (default: from OUT's extension)")
    p.add_argument("--camera", action="append", default=None,
                   help="camera to convert (repeatable; default all; 'left'/'right' resolve)")
    p.add_argument("--left", default=None, help="input camera that 'left' names (when names do not say it)")
    p.add_argument("--right", default=None, help="input camera that 'right' names")
    p.add_argument("--sensor-size", type=positive_int, nargs=2, metavar=("WIDTH", "HEIGHT"), default=None,
                   help="sensor size when the input stores none")
    p.add_argument("--t-unit", choices=("s", "ms", "us", "ns"), default=None,
                   help="time unit of text/npy input (default: detected)")
    p.add_argument("--window-ms", type=positive_int, default=1000,
                   help="window length for streaming (default 1000 ms)")
    p.add_argument("--no-compression", action="store_true", help="write h5/AEDAT4 uncompressed")
    p.add_argument("--overwrite", action="store_true", help="replace OUT if it exists (atomically)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from ..io import RecordingError, convert, detect_format

    options = {k: v for k, v in (("left", args.left), ("right", args.right)) if v is not None}
    if args.t_unit is not None:
        if detect_format(args.input) not in ("text", "npy", "npz"):
            raise RecordingError(f"{args.input}: --t-unit applies to text/npy/npz input only")
        options["t_unit"] = args.t_unit
    bar = None if args.quiet else tqdm(total=0, unit="window", desc=f"convert {args.input.name}")

    def progress(done, total):
        bar.total = total
        bar.update(done - bar.n)

    try:
        info = convert(args.input, args.output, format=args.to, cameras=args.camera,
                       sensor_size=tuple(args.sensor_size) if args.sensor_size else None,
                       window_us=args.window_ms * 1000, compression=None if args.no_compression else "blosc",
                       progress=None if bar is None else progress, overwrite=args.overwrite, **options)
    finally:
        if bar is not None:
            bar.close()
    events = ", ".join(f"{c}: {n}" for c, n in info["events"].items())
    unit = f", input t unit {info['t_unit']}" if "t_unit" in info else ""
    print(f"{args.input} -> {args.output} ({info['format']}; {events} events; t_offset_us {info['t_offset_us']}"
          f"{unit})")
    return 0
