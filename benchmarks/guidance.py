"""What classical guidance buys the learned track: unguided vs guided ActiveEventNet(+) per scene.

Every network runs unguided and guided by ``census_pattern`` hints (its answers and confidence,
:func:`hybridstereo.learned.classical_hints`) with the Gaussian factor acting where
``--where`` says (:class:`hybridstereo.learned.GuidanceSettings`: ``cost`` — the paper's
1/4-resolution cost volume before aggregation, ``output`` — the final full-resolution disparity
probabilities, ``both``). Scenes: texture-less and low-light (the issue's targets), normal indoor
and high-speed, projector on; each scored with :func:`hybridstereo.evaluation.evaluate_sequence`
(dense networks: density 1; the census hints' own density and EPE are printed beside them).
Scenes are simulated once and cached under ``--data`` (shared with ``paper_experiments.py``).

Run from the repository root (minutes on 2 cores; needs the shipped weights)::

    .venv/bin/python benchmarks/guidance.py
    .venv/bin/python benchmarks/guidance.py --models activeeventnet --where output --max-labels 4
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from paper_experiments import cells, print_table, score, simulated  # noqa: E402

from hybridstereo import cpu_info

SCENES = (("texture-less", dict(preset="texture-less")),
          ("low light", dict(preset="indoor", light="low")),
          ("indoor", dict(preset="indoor")),
          ("high-speed", dict(preset="high-speed")))
WHERE = ("cost", "output", "both")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--models", default="activeeventnet,activeeventnet_plus")
    ap.add_argument("--where", nargs="+", choices=WHERE, default=list(WHERE))
    ap.add_argument("--k", type=float, default=10.0, help="peak gain of the Gaussian")
    ap.add_argument("--c", type=float, default=1.0, help="width, 1/4-resolution disparity units")
    ap.add_argument("--duration", type=float, default=0.4, help="simulated seconds per scene (high-speed: ≤ 0.25)")
    ap.add_argument("--max-labels", type=int, default=8, help="labels scored per sequence")
    ap.add_argument("--seed", type=int, default=3)
    ap.add_argument("--data", type=Path, default=Path("out/paper_experiments"), help="simulated scenes (cached)")
    args = ap.parse_args()
    print(f"# CPU: {cpu_info().describe()}", flush=True)  # figures hold for this CPU only

    import torch

    from hybridstereo.evaluation import make_method
    from hybridstereo.learned import GuidanceSettings

    variants = [make_method("census_pattern")]
    for model in (m for m in args.models.split(",") if m):
        variants.append(make_method(model))
        for where in args.where:
            guided = make_method(f"{model}_guided", guidance=GuidanceSettings(k=args.k, c=args.c, where=where))
            variants.append(dataclasses.replace(guided, name=f"{guided.name} ({where})"))
    print(f"# guidance on simulated scenes: cpu, {os.cpu_count()} cpus, torch threads {torch.get_num_threads()}; "
          f"k = {args.k:g}, c = {args.c:g}; {args.max_labels} labels per sequence")
    rows = []
    for condition, kwargs in SCENES:
        recording = simulated(args.data, kwargs, args.duration, args.seed)
        for method in variants:
            print(f"  {condition}: {method.name}", flush=True)
            rows.append([condition, method.name] + cells(score(recording, method, None, args.max_labels)))
    print_table("guided vs unguided (projector on; census_pattern = the hints)",
                ["scene", "method", "EPE", "RMSE", "D1-all", ">1px", "density"], rows)


if __name__ == "__main__":
    main()
