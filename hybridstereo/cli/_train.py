"""``hybridstereo train``: train ActiveEventNet / ActiveEventNet+ / the events + frames fusion on a dataset folder (resumable)."""

from __future__ import annotations

import argparse
import re
from pathlib import Path

from ._args import device, int_list, non_negative_float, non_negative_int, positive_float, positive_int

_CROP = re.compile(r"(\d+):(\d+)x(\d+)")


def _crop_schedule(text: str):
    """``"0:128x256,2000:256x320"`` → ((0, 128, 256), (2000, 256, 320)) (from_step:HEIGHTxWIDTH)."""
    entries = []
    for part in text.split(","):
        m = _CROP.fullmatch(part.strip().lower())
        if m is None:
            raise argparse.ArgumentTypeError(f"expected from_step:HEIGHTxWIDTH entries such as 0:128x256, got {part!r}")
        entries.append(tuple(int(v) for v in m.groups()))
    return tuple(entries)


def _device(text: str) -> str:
    return text if text == "auto" else device(text)


def register(subparsers):
    p = subparsers.add_parser("train", help="train ActiveEventNet(+) or its events + frames fusion on DIR/{train,val} "
                                            "(resumes from OUT)",
                              description="Train with the paper's loss and schedule; resumes from OUT/checkpoint.pt. "
                                          "Multi-process: torchrun --nproc-per-node N -m hybridstereo train ...")
    p.add_argument("--data", default=None, metavar="DIR",
                   help="dataset root written by simulate-dataset (not needed with --curriculum 1)")
    p.add_argument("--out", required=True, metavar="RUN_DIR", help="run folder (checkpoint, metrics.csv, best.safetensors)")
    p.add_argument("--cache", default=None, metavar="DIR", help="precomputed representations (default DIR/.cache/...)")
    p.add_argument("--model", default="activeeventnet",
                   choices=["activeeventnet", "activeeventnet_plus", "activeeventnet_plus_fusion",
                            "activeeventnet_plus_seeded"])
    p.add_argument("--modality", default=None, choices=["events", "frames", "events+frames"],
                   help="inputs of activeeventnet_plus_fusion (default: events+frames for it, events otherwise)")
    p.add_argument("--frame-rate", type=non_negative_float, default=None, metavar="HZ",
                   help="APS rate the dataset's frames are subsampled to (default 15 when the modality uses "
                        "frames; the dataset needs frames: simulate-dataset --aps-rate)")
    p.add_argument("--max-disp", type=positive_int, default=192)
    p.add_argument("--cost-volume", default="dynamic", choices=["dynamic", "attention", "concat", "correlation"])
    p.add_argument("--conv", default="mobilenet", choices=["mobilenet", "standard"])
    p.add_argument("--temporal-cell", default="etc", choices=["etc", "etc_two_gate", "convgru", "convlstm"])
    p.add_argument("--num-bins", type=positive_int, default=3)
    p.add_argument("--representation", default="paper_image")
    p.add_argument("--window-us", type=positive_int, default=None, help="bin length (default: label spacing)")
    p.add_argument("--batch-size", type=positive_int, default=4)
    p.add_argument("--recipe", choices=["default", "paper"], default="default",
                   help="default: AdamW, warm-up + cosine in steps, clipping, weight EMA, coarse intermediate "
                        "stages, augmentation, BatchNorm re-estimation; paper: the paper's Adam and epoch milestones")
    p.add_argument("--lr", type=positive_float, default=1e-3)
    p.add_argument("--epochs", type=positive_int, default=50)
    p.add_argument("--steps", type=positive_int, default=None, help="run length in optimiser steps (default: --epochs)")
    p.add_argument("--warmup-steps", type=non_negative_int, default=100)
    p.add_argument("--lr-milestones", type=int_list, default="10,12,14,16", help="paper recipe: epochs at which lr is halved")
    p.add_argument("--curriculum", type=non_negative_float, default=0.0,
                   help="fraction of each batch from random-dot scenes rendered as event images (1: only those); "
                        "they carry simulated seeds, so fine-tune the seeded network on real seeds with 0")
    p.add_argument("--augment", action=argparse.BooleanOptionalAction, default=True,
                   help="augment paper-image samples: polarity swap, missed / spurious events, hot pixels, mirrored "
                        "rig (default); --no-augment: the cached samples as stored")
    p.add_argument("--ema-decay", type=non_negative_float, default=0.999)
    p.add_argument("--bn-batches", type=non_negative_int, default=8,
                   help="training batches the validated weights' BatchNorm statistics are re-estimated on (0: none)")
    p.add_argument("--init", choices=["identity", "default"], default="identity",
                   help="initial weights of a new run: identity (untrained = winner-take-all on the cost volume) "
                        "or PyTorch's default (the paper's; runs saved before identity init need it to resume)")
    p.add_argument("--temporal-residual", action=argparse.BooleanOptionalAction, default=True,
                   help="ActiveEventNet+ / fusion: a skip around the temporal cell, so weights of ActiveEventNet "
                        "start it (default); --no-temporal-residual: the paper's form")
    p.add_argument("--seed-method", default="simulated", choices=["simulated", "census_pattern", "census", "sgbm"],
                   help="activeeventnet_plus_seeded: seeds drawn from the ground truth (default) or this matcher's "
                        "answers, precomputed once per cached sample (curriculum scenes keep simulated seeds)")
    p.add_argument("--refine-width", type=positive_int, default=32,
                   help="activeeventnet_plus_seeded: channels of its full-resolution refinement (default 32; "
                        "fewer is faster; --init-weights of a wider one narrows its refinement to the channels "
                        "that matter most)")
    p.add_argument("--band-px", type=positive_int, default=4,
                   help="activeeventnet_plus_seeded: half-width of the band searched around the seed (px; default 4)")
    p.add_argument("--teacher", default=None, metavar="FILE",
                   help="activeeventnet_plus_seeded: also pull the answers toward this trained seeded network's "
                        "(distillation; e.g. a narrow --refine-width from the shipped width-32 file)")
    p.add_argument("--distill-weight", type=non_negative_float, default=1.0,
                   help="weight of the distillation term beside the ground-truth terms (with --teacher; default 1)")
    p.add_argument("--train-only", type=lambda t: tuple(x for x in t.split(",") if x), default=(), metavar="PARTS",
                   help="comma-separated top-level parts of the network that train, the rest frozen (e.g. refine: "
                        "the seeded network's U-Net alone); default: all")
    p.add_argument("--crop-schedule", type=_crop_schedule, default="0:128x256,2000:256x320", help="from_step:HxW,... (curriculum)")
    p.add_argument("--precision", default="auto", choices=["auto", "fp32", "bf16"],
                   help="auto (default): bf16 only on a CPU with AMX-BF16 or a bf16 CUDA device, else fp32")
    p.add_argument("--seed", type=non_negative_int, default=0)
    p.add_argument("--val-every", type=positive_int, default=500)
    p.add_argument("--val-samples", type=positive_int, default=200, help="fixed validation samples (evenly spaced)")
    p.add_argument("--checkpoint-every", type=positive_float, default=60.0, metavar="SECONDS")
    p.add_argument("--budget", default=None, help="stop this run after N steps ('500', '500steps') or time ('30m', '2h')")
    p.add_argument("--threads", type=positive_int, default=None, help="torch intra-op threads")
    p.add_argument("--device", type=_device, default="auto", help="auto (default), cpu, cuda, cuda:N or mps")
    p.add_argument("--init-weights", default=None, metavar="FILE",
                   help="fine-tune: start a new run from these weights (same model settings); ignored on resume")
    p.set_defaults(func=run)
    return p


def run(args) -> int:
    import logging
    import sys

    import torch

    from ..learned.training import TrainSettings, parse_budget, train

    if args.threads:
        torch.set_num_threads(args.threads)
    modality = args.modality or ("events+frames" if args.model == "activeeventnet_plus_fusion" else "events")
    frame_rate = args.frame_rate if args.frame_rate is not None else (0.0 if modality == "events" else 15.0)
    make = TrainSettings.paper_recipe if args.recipe == "paper" else TrainSettings
    extra = {} if args.recipe == "paper" else dict(warmup_steps=args.warmup_steps, curriculum=args.curriculum,
                                                      ema_decay=args.ema_decay, bn_batches=args.bn_batches,
                                                      augment=args.augment,
                                                      init=args.init,
                                                      temporal_residual=args.temporal_residual,
                                                      seed_method=args.seed_method, refine_width=args.refine_width,
                                                      band_px=args.band_px, teacher=args.teacher,
                                                      distill_weight=args.distill_weight,
                                                      train_only=args.train_only)
    settings = make(
        model=args.model, modality=modality, frame_rate_hz=frame_rate, max_disp=args.max_disp,
        cost_volume=args.cost_volume, conv=args.conv,
        temporal_cell=args.temporal_cell, num_bins=args.num_bins, representation=args.representation,
        window_us=args.window_us, batch_size=args.batch_size, lr=args.lr, epochs=args.epochs,
        lr_milestones=args.lr_milestones, crop_schedule=args.crop_schedule, precision=args.precision, seed=args.seed,
        val_every=args.val_every, val_max_samples=args.val_samples, checkpoint_every_s=args.checkpoint_every,
        total_steps=args.steps, **extra)
    if not sys.stderr.isatty():  # no progress bar: log lines report the run (cache, validations, checkpoints)
        logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s: %(message)s")
    steps, minutes = parse_budget(args.budget)
    summary = train(settings, args.data, args.out, cache_dir=args.cache, budget_steps=steps, budget_minutes=minutes,
                    device=args.device, init_weights=args.init_weights)
    print(f"{summary['out_dir']}: step {summary['step']}/{summary['total_steps']}, last loss {summary['last_loss']:.4f}, "
          f"best val EPE {summary['best_val_epe']:.4f} ({summary['precision']})")
    best = Path(summary["out_dir"]) / "best.safetensors"
    print(f"best weights: {best}" if best.is_file() else "best weights: none yet (no validation has run)")
    return 0
