"""``hybridstereo simulate``: one simulated active-stereo sequence in the DSEC-like layout (DESIGN §3)."""

from __future__ import annotations

import sys

from ._args import non_negative_float, non_negative_int, positive_float


def _on_off(value: str) -> bool:
    if value not in ("on", "off"):
        raise ValueError(value)
    return value == "on"


def register(subparsers):
    from ..sim import PRESETS

    parser = subparsers.add_parser(
        "simulate",
        help="simulate one stereo event sequence (scene + IR projector + DAVIS346 pair) into DIR/<sequence>/")
    parser.add_argument("--preset", required=True, choices=PRESETS, help="named scene")
    parser.add_argument("--duration", type=positive_float, default=1.0, metavar="SECONDS", help="length (default 1 s)")
    parser.add_argument("--out", required=True, metavar="DIR", help="folder that receives the sequence folder")
    parser.add_argument("--seed", type=non_negative_int, default=0,
                        help="seed of the layout, pattern and noise (default 0)")
    parser.add_argument("--projector", choices=("on", "off"), default="on", help="structured light (default on)")
    parser.add_argument("--light", choices=("normal", "low"), default="normal", help="ambient light level")
    parser.add_argument("--motion", choices=("static", "slow", "fast", "vibration"), default=None,
                        help="motion condition (default: the preset's own)")
    parser.add_argument("--f-mod", type=positive_float, default=60.0, metavar="HZ",
                        help="projector modulation (default 60)")
    parser.add_argument("--modulation", choices=("square", "sine"), default="square")
    parser.add_argument("--label-rate", type=positive_float, default=20.0, metavar="HZ", help="label rate (default 20)")
    parser.add_argument("--aps-rate", type=non_negative_float, default=0.0, metavar="HZ",
                        help="APS frame rate (0 = none)")
    for side in ("left", "right"):
        parser.add_argument(f"--distortion-{side}", type=float, nargs="+", default=None, metavar="K",
                            help=f"radtan lens distortion of the {side} camera: k1 k2 p1 p2 [k3] (default none)")
    parser.add_argument("--name", default=None, help="sequence folder name (default derived from the settings)")
    parser.add_argument("--overwrite", action="store_true", help="replace an existing sequence folder")
    parser.set_defaults(func=run)
    return parser


def run(args) -> int:
    from pathlib import Path

    from ..sim import APSSettings, ProjectorSettings, RigSettings, SimulationSettings
    from ..sim import sequence_name, write_sequence

    projector = ProjectorSettings(enabled=_on_off(args.projector), f_mod_hz=args.f_mod, modulation=args.modulation)
    settings = SimulationSettings.from_preset(args.preset, duration_s=args.duration, projector=projector,
                                              light=args.light, motion=args.motion, seed=args.seed,
                                              label_rate_hz=args.label_rate, aps=APSSettings(rate_hz=args.aps_rate),
                                              rig=RigSettings(distortion_left=args.distortion_left,
                                                              distortion_right=args.distortion_right))
    seq_dir = Path(args.out) / (args.name or sequence_name(settings))
    from tqdm import tqdm

    with tqdm(total=round(settings.duration_s, 3), desc=seq_dir.name, unit="sim-s", file=sys.stderr) as bar:
        def progress(t_s):
            bar.n = round(t_s, 3)
            bar.refresh()

        stats = write_sequence(settings, seq_dir, overwrite=args.overwrite, progress=progress)
    print(f"{seq_dir}: left {stats['left_events_per_s'] / 1e6:.2f} Mev/s, right "
          f"{stats['right_events_per_s'] / 1e6:.2f} Mev/s, internal sampling {stats['geometry_rate_hz']:.0f} Hz "
          f"(steps {stats['step_rate_hz']:.0f} Hz), dropped {stats['left_dropped']}/{stats['right_dropped']}, "
          f"wall {stats['wall_s']:.1f} s")
    return 0
