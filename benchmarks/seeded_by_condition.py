"""The seeded network's validation EPE split by projector on / off, beside its filled census_pattern seed.

Run (after a seeded run with ``--seed-method census_pattern`` has cached its validation seeds):

    .venv/bin/python benchmarks/seeded_by_condition.py /work/data/sim_v4/.cache/paper_image-w50000-T3 \\
        hybridstereo/weights/activeeventnet_plus_seeded.safetensors runs/seeded_v4/best.safetensors

The same fixed frames as training's validation (200 evenly spaced frames of the cache's val split, full
frames, the cached census_pattern seeds); per-frame dense EPE over finite ``0 < gt < 96``, averaged per
condition, then over all frames (training's validation number). That number mixes the two: with the
projector off census_pattern answers (almost) nothing and the network has only its own coarse
correlation, so those frames dominate it.
"""

from __future__ import annotations

import argparse
from collections import defaultdict

import numpy as np
import torch

from hybridstereo import cpu_info
from hybridstereo.learned import load_network, pad_for_network, prepare_for_inference
from hybridstereo.learned.training import CachedSeeds, CachedSplit, decode_paper_codes, seed_folder
from hybridstereo.metrics import fill_nearest


def _padded_map(values: np.ndarray, like: torch.Tensor, top: int) -> torch.Tensor:
    out = torch.full(like.shape[:1] + like.shape[-2:], float("nan"))
    out[:, top:, :values.shape[1]] = torch.from_numpy(values)
    return out


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("cache", help="a training cache folder (holding val/ and its seeds-census_pattern-d96/)")
    parser.add_argument("weights", nargs="+", help="seeded network weight files")
    parser.add_argument("--samples", type=int, default=200)
    parser.add_argument("--max-disp", type=int, default=96)
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    print(f"# CPU: {cpu_info().describe()}")
    split = CachedSplit(f"{args.cache}/val")
    seeds = CachedSeeds(seed_folder(f"{args.cache}/val", "census_pattern", args.max_disp))
    ids = np.unique(np.linspace(0, len(split) - 1, min(len(split), args.samples)).round().astype(int))
    nets = {w: prepare_for_inference(load_network("activeeventnet_plus_seeded", w)) for w in args.weights}
    errors = defaultdict(lambda: defaultdict(list))
    for i in ids:
        condition = "projector on" if "proj-on" in split.samples[i]["sequence"] else "projector off"
        left, right, gt = split.codes(int(i))
        seed, confidence = seeds.crop(int(i))
        valid = np.isfinite(gt) & (gt > 0) & (gt < args.max_disp)
        if not valid.any():
            continue
        filled = fill_nearest(seed)
        if np.isfinite(filled).any():
            errors[condition]["census_pattern filled"].append(np.abs(filled - gt)[valid].mean())
        lp, top = pad_for_network(decode_paper_codes(left)[None], args.max_disp // 4)
        rp, _ = pad_for_network(decode_paper_codes(right)[None], args.max_disp // 4)
        for name, net in nets.items():
            with torch.inference_mode():
                pred = net(lp, rp, _padded_map(seed, lp, top), _padded_map(confidence, lp, top))[0]
            errors[condition][name].append(np.abs(pred[0, top:, :gt.shape[1]].numpy() - gt)[valid].mean())
    print("| condition | method | frames | dense EPE (px) |")
    print("|---|---|---|---|")
    for condition, by_method in errors.items():
        for name, values in by_method.items():
            print(f"| {condition} | {name} | {len(values)} | {np.mean(values):.3f} |")
    for name in nets:  # training's validation number: the mean over every frame
        values = [v for by_method in errors.values() for v in by_method[name]]
        print(f"| all | {name} | {len(values)} | {np.mean(values):.3f} |")


if __name__ == "__main__":
    main()
