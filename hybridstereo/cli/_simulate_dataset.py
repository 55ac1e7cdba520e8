"""``hybridstereo simulate-dataset``: the default simulated training set, ``DIR/{train,val,test}/<sequence>/``.

``--unseen`` writes instead the scenes no training plan uses (:mod:`hybridstereo.sim` ``UNSEEN_SCENES``) as a
test-only dataset.
"""

from __future__ import annotations

from ._args import non_negative_float, non_negative_int, positive_float, positive_int


def register(subparsers):
    parser = subparsers.add_parser(
        "simulate-dataset", help="write the default simulated dataset (train/val/test split fixed by seed; resumable)")
    parser.add_argument("--out", required=True, metavar="DIR", help="dataset root")
    parser.add_argument("--seed", type=non_negative_int, default=None,
                        help="seed of the plan and of every sequence (default 0; with --unseen 1000003)")
    parser.add_argument("--train", type=non_negative_int, default=6, help="training sequences (default 6)")
    parser.add_argument("--val", type=non_negative_int, default=1, help="validation sequences (default 1)")
    parser.add_argument("--test", type=non_negative_int, default=1, help="simulated test sequences (default 1)")
    parser.add_argument("--duration", type=positive_float, default=None, metavar="SECONDS",
                        help="length of each (default 2 s; with --unseen 1 s)")
    parser.add_argument("--no-real-pair", action="store_true",
                        help="leave out the Middlebury motorcycle active recording of the test split")
    parser.add_argument("--aps-rate", type=non_negative_float, default=0.0, metavar="HZ",
                        help="also render grey APS frames at this rate (events + frames training; 30 Hz serves "
                             "5/10/15 Hz subsampling); default 0 = no frames")
    parser.add_argument("--unseen", action="store_true",
                        help="write the unseen evaluation scenes (other textures, sliding layers, strong slant) as "
                             "DIR/test/ instead of the training plan (uses --duration, default 1 s, and --seed)")
    parser.add_argument("--splits", default="train,val,test", metavar="LIST",
                        help="comma-separated splits to write now (default all; e.g. test: the same test sequences "
                             "as a full write, without simulating the others)")
    parser.add_argument("--workers", type=positive_int, default=None, help="parallel processes (default: CPU count)")
    parser.set_defaults(func=run)
    return parser


def run(args) -> int:
    from ..sim import DatasetPlan, simulate_dataset, write_unseen_dataset

    if args.unseen:
        written = write_unseen_dataset(args.out, duration_s=args.duration or 1.0,
                                       seed=1_000_003 if args.seed is None else args.seed)
        print(f"{args.out}: wrote {len(written)} unseen sequence(s)" + ("" if written else " (all present already)"))
        return 0
    plan = DatasetPlan(n_train=args.train, n_val=args.val, n_test=args.test, duration_s=args.duration or 2.0,
                       seed=args.seed or 0, real_pair_in_test=not args.no_real_pair, aps_rate_hz=args.aps_rate)
    splits = tuple(s.strip() for s in args.splits.split(",") if s.strip())
    written = simulate_dataset(args.out, plan, workers=args.workers, splits=splits)
    print(f"{args.out}: wrote {len(written)} sequence(s)" + ("" if written else " (all present already)"))
    return 0
