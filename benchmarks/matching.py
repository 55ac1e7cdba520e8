"""Does a network match? Median |d − gt| at the left event pixels of known-shift random-dot pairs.

    .venv/bin/python benchmarks/matching.py                                   # the shipped networks
    .venv/bin/python benchmarks/matching.py --weights runs/x/best.safetensors  # any weights file

A network that has learned stereo is within ~1 px at every shift and its output moves when the right
view is another scene's ("moved"); one that has not answers about the same value for every shift.
"""

from __future__ import annotations

import argparse

import torch

from hybridstereo import cpu_info
from hybridstereo.learned import SHIFTS_PX, matching_check


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--models", default="activeeventnet,activeeventnet_plus")
    ap.add_argument("--weights", default=None, help="a weights file (then --models names its model)")
    ap.add_argument("--size", default="256x128", help="WIDTHxHEIGHT")
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args()
    print(f"# CPU: {cpu_info().describe()}", flush=True)  # figures hold for this CPU only
    torch.set_num_threads(args.threads)
    width, height = (int(v) for v in args.size.lower().split("x"))
    for model in args.models.split(","):
        rows = matching_check(model, weights=args.weights, height=height, width=width, shifts=SHIFTS_PX)
        print(f"\n### {model} ({args.weights or 'shipped weights'}), {width}x{height}, fp32\n")
        print("| case | median |d − gt| px | mean prediction | mean gt | moved (other right view) |")
        print("|---|---|---|---|---|")
        for r in rows:
            print(f"| {r['case']} | {r['median_error']:.2f} | {r['mean_prediction']:.2f} | {r['mean_gt']:.2f} | "
                  f"{r['moved']:.2f} |")
        passed = sum(r["median_error"] <= 1.0 for r in rows)
        print(f"\n{passed} of {len(rows)} cases within 1 px")


if __name__ == "__main__":
    main()
