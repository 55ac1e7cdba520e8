"""``hybridstereo demo``: the main job on data the library makes itself."""

from __future__ import annotations


def register(subparsers):
    parser = subparsers.add_parser("demo", help="simulate stereo events, run the matchers, write figures and a report")
    parser.add_argument("--out", default="out/demo", help="output folder (default: out/demo)")
    parser.add_argument("--seed", type=int, default=0, help="random seed of the scene")
    parser.set_defaults(func=run)
    return parser


def run(args) -> int:
    from .._demo import run_demo

    run_demo(args.out, seed=args.seed)
    return 0
