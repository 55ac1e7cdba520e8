"""The paper's experiments rerun on simulated data: structured light, low light, motion, bin length.

Each experiment simulates the scenes it needs (cached under ``--data``, so a rerun only
scores), runs every available method on the same labels with the same metrics
(:func:`hybridstereo.evaluation.evaluate_sequence`; each method scored on the pixels it
answered, density beside it) and prints one table:

* ``projector`` — structured light on vs off in a static and a texture-less slow scene;
* ``light``     — normal vs low ambient light (indoor, projector on);
* ``motion``    — slow vs high-speed motion (``indoor`` vs ``high-speed`` presets);
* ``bins``      — accuracy against bin length (5, 10, 20, 50 ms) on the indoor scene, with the
  event-to-depth latency of each method: the wall time from the call that receives the
  events up to the label time (the last event used) to the disparity map (median and 90th
  percentile over labels, this machine's CPU and thread count).

The learned methods join when their shipped weights exist (``hybridstereo/weights``).
Run from the repository root::

    .venv/bin/python benchmarks/paper_experiments.py                       # all four (minutes)
    .venv/bin/python benchmarks/paper_experiments.py --experiments bins --duration 0.5
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

import numpy as np

from hybridstereo import cpu_info

EXPERIMENTS = ("projector", "light", "motion", "bins")
BIN_LENGTHS_MS = (5, 10, 20, 50)
CLASSICAL = ("sgbm", "sgm_recon", "census", "census_pattern")
LEARNED = ("activeeventnet", "activeeventnet_plus", "activeeventnet_plus_seeded")


def scenes(experiment: str) -> list[tuple[str, dict]]:
    """``(condition, from_preset keyword arguments)`` of each scene of an experiment."""
    if experiment == "projector":
        return [(f"{preset} proj-{'on' if on else 'off'}", dict(preset=preset, projector=on))
                for preset in ("static", "texture-less") for on in (True, False)]
    if experiment == "light":
        return [(f"indoor {light}", dict(preset="indoor", light=light)) for light in ("normal", "low")]
    if experiment == "motion":
        return [("indoor slow", dict(preset="indoor")), ("high-speed fast", dict(preset="high-speed"))]
    return [("indoor", dict(preset="indoor"))]


def simulated(data_dir: Path, kwargs: dict, duration_s: float, seed: int):
    """Open (simulating first if needed) one sequence of the given scene."""
    from hybridstereo.io.dataset import open_sequence
    from hybridstereo.sim import SimulationSettings, sequence_name, write_sequence

    kwargs = dict(kwargs)
    preset = kwargs.pop("preset")
    duration = min(duration_s, 0.25) if preset == "high-speed" else duration_s  # ~70 s per simulated s
    settings = SimulationSettings.from_preset(preset, duration_s=duration, seed=seed, **kwargs)
    seq_dir = data_dir / f"{sequence_name(settings)}_{duration:g}s"
    if not seq_dir.is_dir():
        print(f"  simulating {seq_dir.name} ...", flush=True)
        write_sequence(settings, seq_dir)
    return open_sequence(seq_dir)


def methods(names: list[str]) -> list:
    from hybridstereo.evaluation import make_method
    from hybridstereo.learned import MissingWeightsError

    out = []
    for name in names:
        try:
            out.append(make_method(name))
        except MissingWeightsError as exc:
            print(f"  {name} skipped: {exc}")
    return out


def score(recording, method, window_us: int | None, max_labels: int) -> dict:
    from hybridstereo.evaluation import EvalSettings, evaluate_sequence

    result = evaluate_sequence(recording, method, EvalSettings(window_us=window_us, max_labels=max_labels))
    summary = result["summary"]
    ms = np.array([f["ms"] for f in result["frames"]])
    summary["ms_p90"] = float(np.percentile(ms, 90))
    return summary


def print_table(title: str, header: list[str], rows: list[list[str]]) -> None:
    print(f"\n### {title}\n")
    print("| " + " | ".join(header) + " |")
    print("|" + "---|" * len(header))
    for row in rows:
        print("| " + " | ".join(row) + " |")


def cells(s: dict) -> list[str]:
    return [f"{s['epe']:.3f}", f"{s['rmse']:.3f}", f"{s['d1']:.3f}", f"{s['bad1']:.3f}", f"{s['density']:.3f}"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--experiments", nargs="+", choices=EXPERIMENTS, default=list(EXPERIMENTS))
    ap.add_argument("--methods", default=",".join(CLASSICAL + LEARNED),
                    help="comma-separated methods of `hybridstereo eval` (learned ones need shipped weights)")
    ap.add_argument("--duration", type=float, default=0.5, help="simulated seconds per scene (high-speed: ≤ 0.25)")
    ap.add_argument("--max-labels", type=int, default=8, help="labels scored per sequence")
    ap.add_argument("--seed", type=int, default=3)
    ap.add_argument("--data", type=Path, default=Path("out/paper_experiments"), help="simulated scenes (cached)")
    args = ap.parse_args()
    print(f"# CPU: {cpu_info().describe()}", flush=True)  # figures hold for this CPU only

    import torch

    chosen = methods([m for m in args.methods.split(",") if m])
    threads = torch.get_num_threads()
    print(f"# paper experiments on simulated data: cpu, {os.cpu_count()} cpus, torch threads {threads}; "
          f"{args.max_labels} labels per sequence, labels at 20 Hz")
    header = ["condition", "method", "EPE", "RMSE", "D1-all", ">1px", "density"]
    for experiment in args.experiments:
        print(f"\n== {experiment}", flush=True)
        rows = []
        for condition, kwargs in scenes(experiment):
            recording = simulated(args.data, kwargs, args.duration, args.seed)
            if experiment != "bins":
                for method in chosen:
                    rows.append([condition, method.name] + cells(score(recording, method, None, args.max_labels)))
                continue
            for ms in BIN_LENGTHS_MS:
                for method in chosen:
                    s = score(recording, method, ms * 1000, args.max_labels)
                    rows.append([f"{ms} ms", method.name] + cells(s) + [f"{s['ms']:.1f}", f"{s['ms_p90']:.1f}"])
        if experiment == "bins":
            print_table("accuracy and event-to-depth latency against bin length (indoor, projector on)",
                        ["bin", "method", "EPE", "RMSE", "D1-all", ">1px", "density", "latency ms",
                         "p90 ms"], rows)
        else:
            print_table(experiment, header, rows)


if __name__ == "__main__":
    main()
