"""The paper's ablations on simulated data, each row trained with a budget: one table per study.

Studies (``--study``):

* ``temporal-length`` — ActiveEventNet+ with T = 1, 2, 3, 4, 6 bins (paper: EPE 1.995 / 1.890 /
  1.849 / 1.829 / 1.782 on its real dataset);
* ``cost-volume``     — ActiveEventNet with the ``dynamic`` (paper), ``attention``, ``concat`` and
  ``correlation`` cost volumes;
* ``temporal-cell``   — ActiveEventNet+ with the paper's ETC, the public code's two-gate ETC, ConvGRU
  and ConvLSTM;
* ``conv``            — MobileNet blocks (paper) vs standard convolutions;
* ``representation``  — the paper's 3-channel event image, 2-channel counts, a 5-bin voxel grid, a
  time surface and a mixed-density stack;
* ``seed-band``       — the classical-seeded network (census_pattern seeds) with a band of ±2, ±4
  (shipped) and ±8 px around its seed;
* ``seed-method``     — the seeded network (band ±4) trained and scored on the answers of
  census_pattern (shipped), census and SGBM.

The seeded studies train every row with the shipped recipe's curriculum (a quarter of each batch
random-dot scenes) and score each row on its own matcher's answers on the test split
(precomputed like training's, :func:`hybridstereo.learned.training.precompute_seeds`); the ``seed filled`` column is
that matcher's nearest-filled map on the same frames. The two studies share their
``census_pattern, band ±4`` row (one run folder). Start them from the seeded network trained on simulated
seeds (``--init-weights activeeventnet_plus_seeded=training/seeded_v1/best.safetensors``): it has seen no
matcher, so no seed method is favoured; a band other than ±4 re-initialises the five tensors whose shape
depends on it. From scratch, 600 steps on census_pattern's answers did not learn (validation 5.25 → 6.31 →
7.12 px at steps 200 / 400 / 600 with band ±2).

Every row is trained by the function behind ``hybridstereo train`` (:func:`hybridstereo.learned.training.train`,
resumable: rerun the same command after an interruption; a time budget can be raised to continue) on
``DATA/train`` (model selection on ``DATA/val``) and scored on ``DATA/test`` with the same representation,
precomputed like the training data: frame-averaged EPE, RMSE, D1-all over ``0 < gt < 192`` (dense
outputs, density 1), parameters and the median forward time per sample at the test size. Rows are
compared with the first row of their study in the ``EPE ÷ first`` column.

Run from the repository root on a dataset of ``hybridstereo simulate-dataset`` (long: one training per
row; run it under ``nice``)::

    nice -n 19 .venv/bin/python benchmarks/ablations.py --data data/sim_default --study temporal-length --budget 30m
    # a quick end-to-end check (minutes):
    nice -n 19 .venv/bin/python benchmarks/ablations.py --data data/sim_default --study conv --budget 2steps \\
        --crop 64x128 --max-samples 2

A budget in steps is also the schedule's length (warm-up, then cosine to zero at the budget); a budget in
time keeps the recipe's epochs.
"""

from __future__ import annotations

import argparse
import functools
import math
import re
import statistics
import time
from pathlib import Path

import numpy as np

from hybridstereo import cpu_info

STUDIES = {
    "temporal-length": [(f"T = {t}", dict(model="activeeventnet_plus", num_bins=t)) for t in (1, 2, 3, 4, 6)],
    "cost-volume": [(kind, dict(model="activeeventnet", cost_volume=kind))
                    for kind in ("dynamic", "attention", "concat", "correlation")],
    "temporal-cell": [(cell, dict(model="activeeventnet_plus", temporal_cell=cell))
                      for cell in ("etc", "etc_two_gate", "convgru", "convlstm")],
    "conv": [(conv, dict(model="activeeventnet", conv=conv)) for conv in ("mobilenet", "standard")],
    "representation": [(rep, dict(model="activeeventnet", representation=rep))
                       for rep in ("paper_image", "count_image", "voxel_grid", "time_surface", "event_stack")],
    "seed-band": [(f"census_pattern, band ±{band}",
                   dict(model="activeeventnet_plus_seeded", seed_method="census_pattern", band_px=band, curriculum=0.25))
                  for band in (2, 4, 8)],
    "seed-method": [(f"{method}, band ±4",
                     dict(model="activeeventnet_plus_seeded", seed_method=method, curriculum=0.25))
                    for method in ("census_pattern", "census", "sgbm")],
}


def _run_folder(runs: Path, study: str, name: str) -> Path:
    """A row's run folder; the seeded studies share one folder, so their common row is trained once."""
    group = "seeded" if study.startswith("seed-") else study
    return runs / group / re.sub(r"[^A-Za-z0-9_.-]+", "", name.replace("±", "pm").replace(" ", "_"))


def train_row(data: Path, run: Path, overrides: dict, args):
    """Train one row (resumed when its run folder exists); returns (settings, model with the best weights)."""
    import torch

    from hybridstereo.learned import load_weights
    from hybridstereo.learned.training import TrainSettings, parse_budget, train

    h, w = (int(v) for v in args.crop.lower().split("x"))
    steps, minutes = parse_budget(args.budget)
    schedule = dict(total_steps=steps, warmup_steps=min(100, steps // 10)) if steps else {}
    settings = TrainSettings(max_disp=args.max_disp, batch_size=args.batch_size, crop_schedule=((0, h, w),),
                             precision=args.precision, seed=args.seed, val_every=args.val_every,
                             val_max_samples=args.max_samples, **schedule, **overrides)
    start = time.monotonic()
    init = args.init_weights.get(settings.model)  # fine-tune every row of that model from one file
    summary = train(settings, data, run, budget_steps=steps, budget_minutes=minutes, progress=False,
                    init_weights=init)
    print(f"  trained {run.name}: step {summary['step']} ({time.monotonic() - start:.0f} s)", flush=True)
    if (run / "best.safetensors").is_file():
        return settings, load_weights(run / "best.safetensors")
    ckpt = torch.load(run / "checkpoint.pt", map_location="cpu", weights_only=True)  # no validation step yet
    model = settings.build_model(_channels(data, settings))
    model.load_state_dict(ckpt["model"])
    return settings, model


def _channels(data: Path, settings) -> int:
    from hybridstereo.learned.training import CachedSplit

    return CachedSplit(_test_cache(data, settings)).channels


@functools.lru_cache(maxsize=None)
def _test_view(data: Path) -> Path:
    """A folder whose ``test/`` links the test sequences of the training rig's sensor size.

    A precomputed split holds one size; the default dataset's real Middlebury pair has another, so
    it is left out here (and named) — ``hybridstereo eval`` scores it separately.
    """
    import json

    def size(seq: Path):
        meta = json.loads((seq / "meta.json").read_text())
        return meta["width"], meta["height"]

    rig = size(next(p for p in sorted((data / "train").iterdir()) if (p / "meta.json").is_file()))
    view = data / ".cache" / f"ablation-test-{rig[0]}x{rig[1]}"
    (view / "test").mkdir(parents=True, exist_ok=True)
    for seq in sorted((data / "test").iterdir()):
        if not (seq / "meta.json").is_file():
            continue
        if size(seq) != rig:
            print(f"  test sequence {seq.name} ({size(seq)[0]}x{size(seq)[1]}) left out: not the rig's size")
            continue
        link = view / "test" / seq.name
        if not link.exists():
            link.symlink_to(seq.resolve(), target_is_directory=True)
    return view


def _test_cache(data: Path, settings) -> Path:
    from hybridstereo.learned.training import default_window, precompute_split

    window = settings.window_us or default_window(data)
    view = _test_view(data)
    cache = view / f"{settings.representation}-w{window}-T{settings.bins}"
    return precompute_split(view, "test", cache, window_us=window, num_bins=settings.bins,
                            representation=settings.representation)


def _test_seeds(data: Path, settings):
    """The row's matcher's answers on the test split (``CachedSeeds``), or None for a network without a seed."""
    from hybridstereo.learned.training import CachedSeeds, precompute_seeds

    if not settings.seeded:
        return None
    folder = precompute_seeds(_test_view(data), "test", _test_cache(data, settings), method=settings.seed_method,
                              max_disp=settings.max_disp)
    return CachedSeeds(folder)


def score(data: Path, settings, model, max_samples: int) -> dict:
    """Frame-averaged metrics and the median forward time of ``model`` on the test split.

    A seeded row gets its matcher's answers as seed and confidence; ``seed_epe`` is then the dense EPE of
    those answers nearest-filled on the same frames (NaN for other rows, and for frames without an answer).
    """
    import torch

    from hybridstereo.evaluation import average_frames
    from hybridstereo.learned import pad_for_network
    from hybridstereo.learned.training import CachedSplit
    from hybridstereo.metrics import evaluate, fill_nearest

    split = CachedSplit(_test_cache(data, settings))
    seeds = _test_seeds(data, settings)
    ids = np.unique(np.linspace(0, len(split) - 1, min(len(split), max_samples)).round().astype(int))
    model.eval()
    frames, times, seed_errors = [], [], []
    with torch.inference_mode():
        for i in ids:
            left, right, gt = split.sample(int(i))[:3]
            gt = gt.numpy()
            if settings.model == "activeeventnet":
                left, right = left[0], right[0]
            lp, top = pad_for_network(left[None], model.settings.num_disp)
            rp, _ = pad_for_network(right[None], model.settings.num_disp)
            extra = ()
            if seeds is not None:
                seed, confidence = seeds.crop(int(i))
                extra = tuple(pad_for_network(torch.from_numpy(m)[None], model.settings.num_disp, value=math.nan)[0]
                              for m in (seed, confidence))
                filled = fill_nearest(seed)
                valid = np.isfinite(gt) & (gt > 0) & (gt < 192)
                if np.isfinite(filled).any() and valid.any():
                    seed_errors.append(float(np.abs(filled - gt)[valid].mean()))
            start = time.perf_counter()
            out = model(lp, rp, *extra)
            pred = (out[0] if seeds is not None else out)[0, top:, :gt.shape[1]].float().numpy()
            times.append((time.perf_counter() - start) * 1e3)
            frames.append(evaluate(pred, gt, max_disp=192))
    out = average_frames(frames)
    out["ms"] = statistics.median(times[1:] or times)
    out["params"] = sum(p.numel() for p in model.parameters())
    out["seed_epe"] = float(np.mean(seed_errors)) if seed_errors else math.nan
    return out


def fmt(v, digits: int = 3) -> str:
    return "nan" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v:.{digits}f}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, required=True, help="dataset with train/val/test (simulate-dataset)")
    ap.add_argument("--study", nargs="+", choices=sorted(STUDIES), default=["temporal-length"])
    ap.add_argument("--runs", type=Path, default=None, help="run folders (default DATA/ablations)")
    ap.add_argument("--budget", default="30m", help="training budget per row: '30m', '2h', '500steps'")
    ap.add_argument("--max-disp", type=int, default=96, help="96 covers the DAVIS346 rig beyond 0.21 m")
    ap.add_argument("--batch-size", type=int, default=4)
    ap.add_argument("--crop", default="128x256", help="training crop HxW (multiples of 16)")
    ap.add_argument("--precision", choices=("auto", "fp32", "bf16"), default="auto")
    ap.add_argument("--val-every", type=int, default=200)
    ap.add_argument("--max-samples", type=int, default=32, help="validation and test samples scored")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=None, help="torch intra-op threads")
    ap.add_argument("--init-weights", action="append", default=[], metavar="MODEL=FILE",
                    help="start every new row of MODEL from FILE (e.g. activeeventnet_plus=hybridstereo/weights/"
                         "activeeventnet_plus.safetensors: the temporal-length rows share the per-pixel cell's "
                         "weights, so one trained network can be fine-tuned with each T); repeatable")
    args = ap.parse_args()
    print(f"# CPU: {cpu_info().describe()}", flush=True)  # figures hold for this CPU only
    pairs = [item.partition("=") for item in args.init_weights]
    if any(not sep or not path for _, sep, path in pairs):
        ap.error("--init-weights takes MODEL=FILE")
    args.init_weights = {model: path for model, _, path in pairs}

    import torch

    if args.threads:
        torch.set_num_threads(args.threads)
    runs = args.runs or args.data / "ablations"
    print(f"# ablations on {args.data}: budget {args.budget} per row, crop {args.crop}, {args.precision}, "
          f"torch threads {torch.get_num_threads()}")
    for study in args.study:
        print(f"\n== {study}", flush=True)
        rows, first = [], None
        for name, overrides in STUDIES[study]:
            settings, model = train_row(args.data, _run_folder(runs, study, name), overrides, args)
            s = score(args.data, settings, model, args.max_samples)
            first = first if first is not None else s["epe"]
            rows.append([name, fmt(s["epe"]), fmt(s["rmse"]), fmt(s["d1"]), fmt(s["bad3"]),
                         fmt(s["epe"] / first if first else math.nan, 2), fmt(s["seed_epe"]),
                         f"{s['params'] / 1e6:.3f}", fmt(s["ms"], 1)])
        print(f"\n### {study}\n")
        print("| row | EPE | RMSE | D1-all | >3px | EPE ÷ first | seed filled EPE | params (M) | ms |")
        print("|---|---|---|---|---|---|---|---|---|")
        for row in rows:
            print("| " + " | ".join(row) + " |")


if __name__ == "__main__":
    main()
