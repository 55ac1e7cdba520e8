"""How much a network's validation EPE owes to its BatchNorm statistics: as shipped vs re-estimated.

Run (training caches as ``hybridstereo train`` builds them; a seeded network also needs their
census_pattern seeds):

    .venv/bin/python benchmarks/batchnorm_statistics.py --model activeeventnet_plus \\
        --train-cache /work/data/sim_v5/.cache/paper_image-w50000-T3/train \\
        --val-cache /work/data/val_v6/.cache/paper_image-w50000-T3/val \\
        --batches 8 64 --seeds 1 2 --curriculum 0.5 --crop 96x192 --samples 200 [--weights FILE] [--save DIR]

Training re-estimates the validated weights' BatchNorm statistics on ``--bn-batches`` fixed training
batches (``recalibrate_batchnorm``), and those statistics ship in ``best.safetensors``. This re-estimates
them on ``B`` batches drawn with each batch seed (the training mix: ``--curriculum`` random-dot scenes per
batch, ``--crop`` crops) and scores every variant on the same validation frames (training's validation:
``--samples`` evenly spaced whole frames, mean per-frame EPE over finite ``0 < gt < max_disp``). The
spread over seeds is the noise a validation number carries from its statistics. ``--save DIR`` writes
each variant as ``DIR/<model>_bn<B>_s<seed>.safetensors``.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import torch

from hybridstereo import cpu_info
from hybridstereo.learned import load_network, read_weights, save_weights, shipped_weights_path
from hybridstereo.learned.training import (CachedSeeds, CachedSplit, CurriculumSettings, StepBatches, TrainSettings,
                                           evaluate_samples, recalibrate_batchnorm, seed_folder, validation_samples)


def _crop(text: str) -> tuple[int, int]:
    h, w = (int(v) for v in text.lower().split("x"))
    if h % 16 or w % 16:
        raise argparse.ArgumentTypeError(f"--crop: height and width must be multiples of 16, got {text}")
    return h, w


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", required=True,
                        choices=["activeeventnet", "activeeventnet_plus", "activeeventnet_plus_seeded"])
    parser.add_argument("--weights", default=None, help="weights file (default: the shipped one)")
    parser.add_argument("--train-cache", required=True, help="a training split's cache folder")
    parser.add_argument("--val-cache", required=True, help="a validation split's cache folder")
    parser.add_argument("--batches", type=int, nargs="+", default=[8, 64])
    parser.add_argument("--seeds", type=int, nargs="+", default=[1, 2], help="batch seeds per batch count")
    parser.add_argument("--curriculum", type=float, default=0.25)
    parser.add_argument("--crop", type=_crop, default=(128, 256))
    parser.add_argument("--samples", type=int, default=200)
    parser.add_argument("--max-disp", type=int, default=96)
    parser.add_argument("--save", default=None, metavar="DIR")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    print(f"# CPU: {cpu_info().describe()}")
    train_split, val_split = CachedSplit(args.train_cache), CachedSplit(args.val_cache)
    bins = int(train_split.settings["num_bins"])
    if int(val_split.settings["num_bins"]) != bins or (args.model == "activeeventnet") != (bins == 1):
        raise SystemExit(f"caches hold {bins} / {val_split.settings['num_bins']} bins: ActiveEventNet takes a "
                         "1-bin cache, the others a T-bin one, the same for both splits")
    seeded = args.model == "activeeventnet_plus_seeded"
    seeds = ({name: CachedSeeds(seed_folder(folder, "census_pattern", args.max_disp))
              for name, folder in (("train", args.train_cache), ("val", args.val_cache))} if seeded else {})
    settings = TrainSettings(model=args.model, max_disp=args.max_disp, num_bins=bins, val_max_samples=args.samples)
    validation = validation_samples(val_split, settings, real_seeds=seeds.get("val"))

    def forward(model, batch):
        left, right, _, _, _, extra = batch
        if args.model == "activeeventnet":
            left, right = left[:, 0], right[:, 0]
        with torch.no_grad():
            model(left, right, stages="train", **extra)

    print(f"| {args.model} | BN batches | batch seed | validation EPE ({len(validation)} frames) | s |")
    print("|---|---|---|---|---|")
    start = time.perf_counter()
    shipped = load_network(args.model, args.weights)
    source_metadata = read_weights(args.weights or shipped_weights_path(args.model))[1]
    print(f"| as stored | – | – | {evaluate_samples(shipped, validation, settings, 'cpu'):.4f} "
          f"| {time.perf_counter() - start:.0f} |", flush=True)
    for n in args.batches:
        for seed in args.seeds:
            start = time.perf_counter()
            net = load_network(args.model, args.weights)
            batches = StepBatches(train_split, batch_size=4, num_bins=bins, seed=seed, crop_at=lambda step: args.crop,
                                  curriculum=args.curriculum, augment=False, total_steps=n,
                                  curriculum_settings=CurriculumSettings(max_disp=args.max_disp),
                                  seeds=seeded, real_seeds=seeds.get("train"))
            recalibrate_batchnorm(net, (batches[j] for j in range(n)), forward)
            epe = evaluate_samples(net, validation, settings, "cpu")
            print(f"| re-estimated | {n} | {seed} | {epe:.4f} | {time.perf_counter() - start:.0f} |", flush=True)
            if args.save:  # the source's metadata (training settings, step) kept, the re-estimation added
                provenance = {k: v for k, v in source_metadata.items() if k not in ("format", "model", "settings")}
                provenance.update(val_epe=f"{epe:.4f}", batchnorm=json.dumps(
                    {"batches": n, "batch_seed": seed, "curriculum": args.curriculum, "crop": list(args.crop),
                     "train_cache": str(args.train_cache), "val_cache": str(args.val_cache),
                     "val_samples": len(validation)}))
                save_weights(net, Path(args.save) / f"{args.model}_bn{n}_s{seed}.safetensors", metadata=provenance)


if __name__ == "__main__":
    main()
