"""Does a fresh network start learning to match? Validation EPE vs step for each initialisation.

    .venv/bin/python benchmarks/init_probe.py                        # identity vs default, 200 steps each
    .venv/bin/python benchmarks/init_probe.py --inits identity --steps 300

A micro training run per initialisation on curriculum scenes (64×128 crops, max_disp 48, batch 4,
AdamW 1e-3, gradient clipping 5, the paper's stage-weighted loss with coarse intermediate stages),
the same batches for every initialisation, validated on 32 fixed scenes against the floor (one
constant disparity per scene, the median of its ground truth). About 2.5 s per step on one thread.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from hybridstereo import cpu_info
from hybridstereo.learned import ActiveEventNet
from hybridstereo.learned.training import (
    CurriculumSettings,
    decode_paper_codes,
    identity_init,
    paper_loss,
    paper_palette,
    render_pair,
)

HEIGHT, WIDTH, MAX_DISP, BATCH = 64, 128, 48, 4


def _batch(seeds, settings, palette):
    samples = []
    for seed in seeds:
        left, right, gt = render_pair(np.random.default_rng(seed), HEIGHT, WIDTH, settings=settings)
        samples.append((decode_paper_codes(left, palette)[0], decode_paper_codes(right, palette)[0],
                        torch.from_numpy(gt)))
    return [torch.stack(column) for column in zip(*samples)]


def _epe(net, left, right, gt) -> float:
    net.eval()
    with torch.no_grad():
        pred = net(left, right)
    net.train()
    return float((pred - gt).abs().mean())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--inits", default="identity,default")
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--every", type=int, default=50)
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args()
    print(f"# CPU: {cpu_info().describe()}", flush=True)  # figures hold for this CPU only
    torch.set_num_threads(args.threads)
    settings, palette = CurriculumSettings(max_disp=MAX_DISP), paper_palette()
    val = _batch([[5, i] for i in range(32)], settings, palette)
    floor = float(np.mean([(g - g.median()).abs().mean() for g in val[2]]))
    print(f"floor (one constant per scene): {floor:.2f} px\n")
    print("| init | " + " | ".join(f"step {s}" for s in range(0, args.steps + 1, args.every)) + " | s/step |")
    print("|---|" + "---|" * (args.steps // args.every + 2))
    for init in args.inits.split(","):
        torch.manual_seed(0)
        net = ActiveEventNet(max_disp=MAX_DISP)
        if init == "identity":
            identity_init(net)
        optimizer = torch.optim.AdamW(net.parameters(), lr=1e-3, weight_decay=1e-4)
        curve, start = [_epe(net, *val)], time.perf_counter()
        for step in range(1, args.steps + 1):
            left, right, gt = _batch([[1, step, k] for k in range(BATCH)], settings, palette)
            loss, _ = paper_loss(net(left, right, stages="train"), gt, max_disp=MAX_DISP)
            optimizer.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(net.parameters(), 5.0)
            optimizer.step()
            if step % args.every == 0:
                curve.append(_epe(net, *val))
        per_step = (time.perf_counter() - start) / args.steps
        print(f"| {init} | " + " | ".join(f"{e:.2f}" for e in curve) + f" | {per_step:.2f} |", flush=True)


if __name__ == "__main__":
    main()
