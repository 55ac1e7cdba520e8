"""Does the seeded network learn to beat its filled seed? A short training probe on simulated seeds.

Run (needs a T = 3 paper-image cache of a dataset, e.g. the one `hybridstereo train --num-bins 3 --data
data/sim_v3` writes):

    .venv/bin/python benchmarks/seeded_probe.py --cache data/sim_v3/.cache/paper_image-w50000-T3/train \
        --model seeded --steps 150          # the network in hybridstereo/learned/_seeded.py
    ... --model plain                       # the reference: a full-resolution U-Net on the seed maps alone
    ... --weights 1,0,0,0                   # the seeded loss's term weights (disparity, coarse, band, confidence)

Batches: 96×192 crops, batch 4, 30 % curriculum scenes, augmentation, simulated seeds (StepBatches, seed 0:
the same batches for every model); AdamW 1e-3, gradient clipping 5, 1 thread. Prints, every 25 steps, the
mean EPE of the filled seed and of the network's answer over those steps' training batches (before each
update). The numbers in the `_seeded.py` docstring are the means over steps 126–150 (AMD EPYC, 1 thread):
filled seed 2.012; plain 1.805; seeded 1.897 (the version before session 8, with a 1/4-resolution
refinement: 2.005, in git history).
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from hybridstereo import cpu_info
from hybridstereo.learned import ActiveEventNetPlusSeeded, fill_seed
from hybridstereo.learned.training import CachedSplit, CurriculumSettings, StepBatches, seeded_loss

MAX_DISP = 96


class PlainRefiner(nn.Module):
    """Reference: a full-resolution U-Net on [event image, filled seed, validity, confidence, distance] → residual."""

    def __init__(self, width: int = 32):
        super().__init__()

        def block(i, o, stride=1):
            return nn.Sequential(nn.Conv2d(i, o, 3, stride, 1), nn.BatchNorm2d(o), nn.ReLU(inplace=True))

        self.e1 = nn.Sequential(block(7, width), block(width, width))
        self.e2 = nn.Sequential(block(width, 2 * width, 2), block(2 * width, 2 * width))
        self.e3 = nn.Sequential(block(2 * width, 2 * width, 2), block(2 * width, 2 * width))
        self.d2, self.d1 = block(4 * width, 2 * width), block(3 * width, width)
        self.out = nn.Conv2d(width, 1, 3, 1, 1)
        nn.init.zeros_(self.out.weight)
        nn.init.zeros_(self.out.bias)

    def forward(self, left, right, seed, seed_confidence):
        valid = torch.isfinite(seed)
        filled, dist = fill_seed(seed)
        filled = torch.nan_to_num(filled, nan=30.0)
        conf = torch.nan_to_num(seed_confidence) * valid
        x = torch.cat((left[:, -1], (filled / MAX_DISP)[:, None], valid[:, None].float(), conf[:, None],
                       (dist.clamp(max=32) / 32)[:, None]), 1)
        e1 = self.e1(x)
        e2 = self.e2(e1)
        e3 = self.e3(e2)
        d2 = self.d2(torch.cat((F.interpolate(e3, scale_factor=2), e2), 1))
        d1 = self.d1(torch.cat((F.interpolate(d2, scale_factor=2), e1), 1))
        return filled + self.out(d1)[:, 0]


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cache", required=True, help="a T = 3 paper-image training cache folder")
    ap.add_argument("--model", choices=("seeded", "plain"), default="seeded")
    ap.add_argument("--steps", type=int, default=150)
    ap.add_argument("--lr", type=float, default=1e-3)
    ap.add_argument("--weights", default="1,0.2,0.5,0.1", help="seeded loss term weights")
    args = ap.parse_args()
    torch.set_num_threads(1)
    print(f"CPU: {cpu_info().describe()}; torch {torch.__version__}, 1 thread, fp32")
    batches = StepBatches(CachedSplit(args.cache), batch_size=4, num_bins=3, seed=0, crop_at=lambda s: (96, 192),
                          curriculum=0.3, augment=True, curriculum_settings=CurriculumSettings(max_disp=MAX_DISP),
                          total_steps=1000, seeds=True)
    torch.manual_seed(0)
    model = ActiveEventNetPlusSeeded(max_disp=MAX_DISP, num_bins=3) if args.model == "seeded" else PlainRefiner()
    optimizer = torch.optim.AdamW(model.parameters(), lr=args.lr, weight_decay=1e-4)
    term_weights = tuple(float(v) for v in args.weights.split(","))
    history, t0 = [], time.process_time()
    for step in range(args.steps):
        left, right, gt, _, _, extra = batches[step]
        mask = torch.isfinite(gt) & (gt > 0) & (gt < MAX_DISP)
        filled = torch.nan_to_num(fill_seed(extra["seed"])[0], nan=30.0)
        if args.model == "seeded":
            outputs = model(left, right, extra["seed"], extra["seed_confidence"], stages="train")
            loss, _ = seeded_loss(outputs, gt, max_disp=MAX_DISP, weights=term_weights)
            disparity = outputs[0]
        else:
            disparity = model(left, right, extra["seed"], extra["seed_confidence"])
            loss = F.smooth_l1_loss(disparity[mask], gt[mask])
        history.append(((filled[mask] - gt[mask]).abs().mean().item(),
                        (disparity.detach()[mask] - gt[mask]).abs().mean().item()))
        optimizer.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 5.0)
        optimizer.step()
        if (step + 1) % 25 == 0:
            recent = np.array(history[-25:])
            print(f"{args.model} step {step + 1}: filled seed EPE {recent[:, 0].mean():.3f}, model EPE "
                  f"{recent[:, 1].mean():.3f} px ({time.process_time() - t0:.0f} CPU-s)", flush=True)


if __name__ == "__main__":
    main()
