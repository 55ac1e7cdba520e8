"""``hybridstereo demo``: the main job on data the library makes itself."""

from __future__ import annotations

from ._args import non_negative_int, positive_float


def register(subparsers):
    parser = subparsers.add_parser("demo", help="simulate stereo events, run both tracks, write figures and a report")
    parser.add_argument("--out", default="out/demo", help="output folder (default: out/demo); reruns reuse it")
    parser.add_argument("--duration", type=positive_float, default=0.4, metavar="SECONDS",
                        help="length of each simulated sequence (default 0.4 s, 8 labels)")
    parser.add_argument("--seed", type=non_negative_int, default=0, help="random seed of the scenes")
    parser.set_defaults(func=run)
    return parser


def run(args) -> int:
    from .._demo import run_demo

    run_demo(args.out, duration_s=args.duration, seed=args.seed)
    return 0
