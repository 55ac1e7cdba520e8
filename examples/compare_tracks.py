"""Both tracks on one simulated sequence: one figure, one table.

    python examples/compare_tracks.py [--preset texture-less] [--light low] [--out out/compare_tracks]

Simulates one sequence (DESIGN §3 layout under OUT/data), runs the classical methods
(OpenCV SGBM on event images, SGBM on model-based reconstructions, census SGM on event
images and on lock-in pattern images) and the learned ones (ActiveEventNet,
ActiveEventNet+, with the shipped weights or ``--weights MODEL=PATH``) through the same
evaluation protocol, and writes ``table.md`` and ``figure.png`` (events, ground truth,
each method's disparity and error map) for the last label.
"""

from __future__ import annotations

import argparse
import shutil
from pathlib import Path

import torch

from hybridstereo.evaluation import (EvalSettings, FigureCollector, find_sequences, make_method, markdown_report,
                                     run_evaluation)
from hybridstereo.sim import SimulationSettings, sequence_name, write_sequence

CLASSICAL = ("sgbm", "sgm_recon", "census", "census_pattern")
LEARNED = ("activeeventnet", "activeeventnet_plus")


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--preset", default="indoor")
    parser.add_argument("--light", default="normal", choices=("normal", "low"))
    parser.add_argument("--projector", default="on", choices=("on", "off"))
    parser.add_argument("--duration", type=float, default=0.5)
    parser.add_argument("--seed", type=int, default=7)
    parser.add_argument("--weights", action="append", default=[], metavar="MODEL=PATH")
    parser.add_argument("--out", default="out/compare_tracks")
    args = parser.parse_args(argv)

    out = Path(args.out)
    settings = SimulationSettings.from_preset(args.preset, duration_s=args.duration, light=args.light,
                                              projector=args.projector == "on", seed=args.seed)
    seq_dir = out / "data" / sequence_name(settings)
    if not seq_dir.is_dir():
        write_sequence(settings, seq_dir)
    weights = dict(item.split("=", 1) for item in args.weights)
    methods = [make_method(m) for m in CLASSICAL] + [make_method(m, weights=weights.get(m)) for m in LEARNED]
    sequences = find_sequences(seq_dir)
    last = int(round(args.duration * settings.label_rate_hz)) - 1
    figures = FigureCollector(out / "figures", (last,))
    shutil.rmtree(out / "partial", ignore_errors=True)  # the weights may have changed: score afresh
    rows = run_evaluation(sequences, methods, out, EvalSettings(), on_prediction=figures)
    (path,) = figures.write()
    shutil.copy(path, out / "figure.png")
    table = markdown_report(rows, device="cpu", threads=torch.get_num_threads(), max_disp=192)
    (out / "table.md").write_text(table)
    print(table)
    print(f"wrote {out / 'table.md'} and {out / 'figure.png'}")


if __name__ == "__main__":
    main()
