"""Plot a training run's curves: loss vs step, validation EPE vs step and vs CPU-hours.

    .venv/bin/python scripts/plot_training.py RUN_DIR [RUN_DIR ...] --out curves.png

Reads each run's ``metrics.csv`` (columns of ``hybridstereo.learned._train.METRIC_COLUMNS``); runs are
overlaid, labelled by folder name.
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path

import numpy as np


def read_metrics(run: Path, loss_column: str = "loss") -> dict[str, np.ndarray]:
    with open(run / "metrics.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    step = np.array([int(r["step"]) for r in rows])
    loss = np.array([float(r[loss_column]) for r in rows])
    cpu_h = np.array([float(r.get("cpu_s") or "nan") for r in rows]) / 3600
    val = np.array([float(r["val_epe"]) if r["val_epe"] else np.nan for r in rows])
    return {"step": step, "loss": loss, "cpu_h": cpu_h, "val": val}


def main() -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+", type=Path)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--smooth", type=int, default=50, help="moving-average window of the loss (steps)")
    ap.add_argument("--loss-column", default="loss",
                    help="metrics.csv column to plot as the loss (loss0: the final disparity's ground-truth term, "
                         "comparable between runs whose totals add other terms, e.g. distillation)")
    args = ap.parse_args()
    fig, axes = plt.subplots(1, 3, figsize=(15, 4))
    for run in args.runs:
        m = read_metrics(run, args.loss_column)
        k = max(1, min(args.smooth, len(m["loss"])))
        smooth = np.convolve(m["loss"], np.ones(k) / k, mode="valid")
        axes[0].plot(m["step"][k - 1:], smooth, label=run.name)
        has = np.isfinite(m["val"])
        axes[1].plot(m["step"][has], m["val"][has], "o-", label=run.name)
        axes[2].plot(m["cpu_h"][has], m["val"][has], "o-", label=run.name)
    axes[0].set(xlabel="step", ylabel=f"training {args.loss_column} (mean of {args.smooth} steps)", yscale="log")
    axes[1].set(xlabel="step", ylabel="validation EPE (px)")
    axes[2].set(xlabel="CPU-hours", ylabel="validation EPE (px)")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend()
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=90)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
