"""Training loop of ActiveEventNet / ActiveEventNet+ / its events + frames fusion, sized for a CPU budget.

Default recipe (``schedule="cosine"``): AdamW, linear warm-up then cosine decay over the run's steps,
gradient-norm clipping, an exponential moving average of the weights, the three intermediate stages
supervised at 1/4 resolution (``stages="train"``), augmented paper-image samples and, mixed in at
``curriculum``, random-dot scenes rendered straight to event images (:mod:`._curriculum`; ``1.0`` trains
on them alone, without a dataset). Before each validation the averaged weights' BatchNorm statistics
are re-estimated on fixed training batches; ``best.safetensors`` holds those weights.
``TrainSettings.paper_recipe()`` is the paper's recipe (Adam, lr halved at epochs 10–16, all stages at
full resolution, nothing else), kept as the baseline.

Loss: ``Σ_n w_n · SmoothL1(pred_n, gt)`` over pixels with finite ``0 < gt < max_disp``, stage weights
0.5/0.5/0.7/1.0 (:mod:`._loss`). Batches come from :class:`~._samples.StepBatches`, a pure function of
``(seed, step)``, so a run stopped and resumed from its checkpoint (model, optimiser, weight average,
torch RNG state, step, CPU time) continues exactly as the uninterrupted run. Multi-process data
parallelism through ``torchrun`` (DistributedDataParallel; gloo on CPU, nccl on GPU): each rank takes
its share of the global batch, rank 0 writes checkpoints, the CSV log and ``best.safetensors``.

Events + frames (``model="activeeventnet_plus_fusion"``): ``modality`` picks events, frames or both
and ``frame_rate_hz`` the APS rate the frames are subsampled to; each sample takes the newest kept
frame pair at or before its label (cropped like the events, normalised by
:func:`~hybridstereo.learned.frames_to_tensor`) and its age. Samples before the first frame train
the events-only path (``"events+frames"``) or are left out (``"frames"``).
"""

from __future__ import annotations

import csv
import hashlib
import json
import logging
import math
import os
import sys
import time
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path

import numpy as np
import torch

from .._cpu import PRECISIONS, UnsupportedPrecisionError, cpu_info, resolve_precision
from ._curriculum import CURRICULUM_VERSION, CurriculumSettings
from ._data import CachedSplit, decode_paper_codes, precompute_split
from ._errors import ModelSettingsError
from ._init import INITS, identity_init
from ._fusion import MODALITIES, ActiveEventNetPlusFusion
from ._loss import distillation_loss, paper_loss, seeded_loss
from ._models import ActiveEventNet, ActiveEventNetPlus
from ._seed_cache import SEED_METHODS, CachedSeeds, precompute_seeds, seed_folder
from ._seeded import ActiveEventNetPlusSeeded
from ._predict import pad_for_network
from ._samples import StepBatches, curriculum_validation_set, seed_inputs
from ._schedule import SCHEDULES, WeightAverage, learning_rate, recalibrate_batchnorm
from ._weights import load_weights, save_weights, transfer_weights

TRAINABLE = ("activeeventnet", "activeeventnet_plus", "activeeventnet_plus_fusion", "activeeventnet_plus_seeded")
CHECKPOINT = "checkpoint.pt"
BEST = "best.safetensors"
METRICS = "metrics.csv"
log = logging.getLogger("hybridstereo.train")


@dataclass(frozen=True)
class TrainSettings:
    """Settings of :func:`train` (everything that decides the trained weights).

    Attributes
    ----------
    model : {"activeeventnet", "activeeventnet_plus", "activeeventnet_plus_fusion"}
    max_disp, cost_volume, conv, temporal_cell, num_bins
        Network settings (``num_bins`` for ActiveEventNet+ and the fusion; ActiveEventNet uses one bin).
    modality : {"events", "frames", "events+frames"}
        Inputs of ``activeeventnet_plus_fusion`` (the other models take ``"events"`` only).
    frame_rate_hz : float
        APS frame rate the dataset's frames are subsampled to (> 0 exactly when the modality uses
        frames; the dataset must hold frames at this rate or a multiple of it).
    representation : str
        ``"paper_image"`` or a function name of :mod:`hybridstereo.representations`.
    window_us : int or None
        Bin length; None = the median label spacing of the first training sequence.
    batch_size : int
        Global batch (split across ``torchrun`` ranks).
    lr : float
        Peak learning rate.
    schedule : {"cosine", "paper"}
        ``"cosine"``: ``warmup_steps`` of linear warm-up, then cosine decay to 2 % of ``lr`` at
        ``total_steps``; ``"paper"``: ``lr`` halved (``lr_gamma``) at the epochs ``lr_milestones``.
    epochs, total_steps : int
        Run length: ``total_steps`` optimiser steps, or (None) ``epochs`` passes over the split.
    warmup_steps : int
    optimizer : {"adamw", "adam"}
        AdamW with decoupled ``weight_decay``, or the paper's Adam (0.9, 0.999).
    weight_decay, grad_clip : float
        AdamW weight decay; maximum global gradient norm (0: no clipping).
    ema_decay : float
        Per-step decay of the weight average that is validated and exported (0: the raw weights).
    coarse_stages : bool
        Supervise the three intermediate stages at 1/4 resolution (``stages="train"``).
    curriculum : float
        Fraction of each batch drawn from random-dot scenes (:mod:`._curriculum`); 1 needs no dataset.
        The scenes have no APS frames: with ``events+frames`` they train the events-only path (a frames-only
        network takes none).
    augment : bool
        Augment paper-image samples without frames (:func:`~._samples.augment_codes`); other caches
        are used as stored.
    bn_batches : int
        Training batches the validated weights' BatchNorm statistics are re-estimated on (0: none).
    init : {"identity", "default"}
        Initial weights of a new run: ``"identity"`` (:func:`~._init.identity_init`: the untrained
        network is winner-take-all on its cost volume) or PyTorch's default (the paper's).
    temporal_residual : bool
        ActiveEventNet+ and the fusion: a skip around the temporal cell (see
        :class:`~._temporal.TemporalFusion`); with ``init="identity"`` an ActiveEventNet+ fine-tuned
        from ActiveEventNet weights starts as that network. False is the paper's form.
    refine_width : int
        The seeded network: channels of its full-resolution refinement (its speed; see
        :class:`~hybridstereo.learned.ActiveEventNetPlusSeededSettings`).
    band_px : int
        The seeded network: half-width of its band around the seed (px; ``2·band_px + 1`` disparities).
    seed_method : {"simulated", "census_pattern", "census", "sgbm"}
        The seeded network: seeds drawn from the ground truth (``"simulated"``, :mod:`._seeds`) or this
        matcher's real answers, precomputed per sample (:mod:`._seed_cache`; curriculum scenes keep
        simulated seeds); validation frames get the same kind.
    teacher : str or None
        The seeded network: a trained seeded network's weights file whose answers the student is also pulled
        to (distillation, :func:`~._loss.distillation_loss`; e.g. a narrow, fast network from the wide one).
        Its SHA-256 is kept in the checkpoint: a run resumes only with the same file.
    distill_weight : float
        Weight of the distillation term beside the ground-truth terms (with ``teacher``).
    train_only : tuple of str
        Names of the network's top-level parts whose parameters train (e.g. ``("refine",)``: the seeded
        network's U-Net alone, on features it was given); empty: every parameter. The others stay as
        initialised (``init_weights``) and take no gradient, which also saves their backward pass.
    crop_schedule : tuple of (from_step, height, width)
        Random-crop size from each step on (multiples of 16; clipped to the frame).
    stage_weights : tuple of 4 floats
    precision : {"auto", "fp32", "bf16"}
        bf16 autocast for the forward pass; ``"auto"`` is resolved once when a run starts
        (:func:`hybridstereo.resolve_precision`: bf16 only with AMX-BF16 or a bf16 CUDA device) and
        the run keeps that precision when resumed, whatever CPU resumes it.
    seed : int
    val_every : int
        Steps between validations (and best-model selection on the validation split).
    val_max_samples : int
        Validation samples used (evenly spaced over the split).
    checkpoint_every_s : float
        Seconds between checkpoints (also written at the end of every run).
    """

    model: str = "activeeventnet"
    max_disp: int = 192
    cost_volume: str = "dynamic"
    conv: str = "mobilenet"
    temporal_cell: str = "etc"
    num_bins: int = 3
    modality: str = "events"
    frame_rate_hz: float = 0.0
    representation: str = "paper_image"
    window_us: int | None = None
    batch_size: int = 4
    lr: float = 1e-3
    schedule: str = "cosine"
    epochs: int = 50
    total_steps: int | None = None
    warmup_steps: int = 100
    lr_milestones: tuple = (10, 12, 14, 16)
    lr_gamma: float = 0.5
    optimizer: str = "adamw"
    weight_decay: float = 1e-4
    grad_clip: float = 5.0
    ema_decay: float = 0.999
    coarse_stages: bool = True
    curriculum: float = 0.0
    augment: bool = True
    bn_batches: int = 8
    init: str = "identity"
    temporal_residual: bool = True
    seed_method: str = "simulated"
    refine_width: int = 32
    band_px: int = 4
    teacher: str | None = None
    distill_weight: float = 1.0
    train_only: tuple = ()
    crop_schedule: tuple = ((0, 128, 256), (2000, 256, 320))
    stage_weights: tuple = (0.5, 0.5, 0.7, 1.0)
    precision: str = "auto"
    seed: int = 0
    val_every: int = 500
    val_max_samples: int = 32
    checkpoint_every_s: float = 60.0

    def __post_init__(self):
        if self.model not in TRAINABLE:
            raise ModelSettingsError(f"model must be one of {', '.join(TRAINABLE)}, got {self.model!r}")
        if self.modality not in MODALITIES:
            raise ModelSettingsError(f"modality must be one of {', '.join(MODALITIES)}, got {self.modality!r}")
        if self.modality != "events" and self.model != "activeeventnet_plus_fusion":
            raise ModelSettingsError(f"modality {self.modality!r} needs model='activeeventnet_plus_fusion', "
                                     f"got model={self.model!r}")
        if not (isinstance(self.frame_rate_hz, (int, float)) and self.frame_rate_hz >= 0):
            raise ModelSettingsError(f"frame_rate_hz must be a number ≥ 0, got {self.frame_rate_hz!r}")
        if (self.frame_rate_hz > 0) != self.uses_frames:
            raise ModelSettingsError(
                f"frame_rate_hz must be > 0 exactly when the modality uses frames; got modality "
                f"{self.modality!r} with frame_rate_hz={self.frame_rate_hz!r}"
                + (" (set frame_rate_hz, e.g. 15)" if self.uses_frames else " (set frame_rate_hz=0)"))
        if self.precision not in PRECISIONS:
            raise ModelSettingsError(f"precision must be one of {PRECISIONS}, got {self.precision!r}")
        for name in ("batch_size", "epochs", "val_every", "val_max_samples"):
            if not isinstance(getattr(self, name), int) or getattr(self, name) < 1:
                raise ModelSettingsError(f"{name} must be a positive integer, got {getattr(self, name)!r}")
        if len(self.stage_weights) != 4:
            raise ModelSettingsError(f"stage_weights must have 4 entries, got {self.stage_weights!r}")
        if not self.crop_schedule or self.crop_schedule[0][0] != 0:
            raise ModelSettingsError(f"crop_schedule must start at step 0, got {self.crop_schedule!r}")
        for entry in self.crop_schedule:
            if len(entry) != 3 or entry[1] % 16 or entry[2] % 16 or min(entry[1:]) < 16:
                raise ModelSettingsError(f"crop_schedule entries are (from_step, height, width) with sizes "
                                         f"multiples of 16, got {entry!r}")
        if not self.lr > 0:
            raise ModelSettingsError(f"lr must be positive, got {self.lr!r}")
        if self.schedule not in SCHEDULES:
            raise ModelSettingsError(f"schedule must be one of {SCHEDULES}, got {self.schedule!r}")
        if self.init not in INITS:
            raise ModelSettingsError(f"init must be one of {INITS}, got {self.init!r}")
        if self.optimizer not in ("adamw", "adam"):
            raise ModelSettingsError(f"optimizer must be 'adamw' or 'adam', got {self.optimizer!r}")
        if self.total_steps is not None and (not isinstance(self.total_steps, int) or self.total_steps < 1):
            raise ModelSettingsError(f"total_steps must be a positive integer or None, got {self.total_steps!r}")
        for name in ("warmup_steps", "bn_batches"):
            if not isinstance(getattr(self, name), int) or getattr(self, name) < 0:
                raise ModelSettingsError(f"{name} must be an integer ≥ 0, got {getattr(self, name)!r}")
        for name in ("weight_decay", "grad_clip"):
            if not (isinstance(getattr(self, name), (int, float)) and getattr(self, name) >= 0):
                raise ModelSettingsError(f"{name} must be a number ≥ 0, got {getattr(self, name)!r}")
        if not (isinstance(self.ema_decay, (int, float)) and 0 <= self.ema_decay < 1):
            raise ModelSettingsError(f"ema_decay must be in [0, 1), got {self.ema_decay!r}")
        if not (isinstance(self.curriculum, (int, float)) and 0 <= self.curriculum <= 1):
            raise ModelSettingsError(f"curriculum must be a fraction in [0, 1], got {self.curriculum!r}")
        if self.modality == "frames" and self.curriculum > 0:
            raise ModelSettingsError("curriculum: random-dot scenes have no APS frames, so a frames-only network "
                                     f"cannot learn from them; use curriculum=0 (got {self.curriculum!r})")
        if self.seed_method not in SEED_METHODS:
            raise ModelSettingsError(f"seed_method must be one of {SEED_METHODS}, got {self.seed_method!r}")
        if self.refine_width != 32 and not self.seeded:
            raise ModelSettingsError(f"refine_width is for model='activeeventnet_plus_seeded', got {self.model!r}")
        if self.band_px != 4 and not self.seeded:
            raise ModelSettingsError(f"band_px is for model='activeeventnet_plus_seeded', got {self.model!r}")
        if self.seed_method != "simulated" and not self.seeded:
            raise ModelSettingsError(f"seed_method {self.seed_method!r} is for model='activeeventnet_plus_seeded'")
        if self.teacher is not None and not (self.seeded and isinstance(self.teacher, str) and self.teacher):
            raise ModelSettingsError(f"teacher (a weights file) is for model='activeeventnet_plus_seeded', got "
                                     f"teacher={self.teacher!r} with model={self.model!r}")
        if not (isinstance(self.distill_weight, (int, float)) and self.distill_weight >= 0):
            raise ModelSettingsError(f"distill_weight must be a number ≥ 0, got {self.distill_weight!r}")
        if self.seeded and self.representation != "paper_image":
            raise ModelSettingsError("activeeventnet_plus_seeded trains on paper images (its seeds are simulated "
                                     f"from their events), got representation {self.representation!r}")
        parts = {name for name, _ in self.build_model().named_children()}  # also validates the network settings
        if not isinstance(self.train_only, tuple):
            raise ModelSettingsError(f"train_only must be a tuple of part names, got {self.train_only!r}")
        unknown = [name for name in self.train_only if name not in parts]
        if unknown:
            raise ModelSettingsError(f"train_only: {unknown!r} are not parts of {self.model} "
                                     f"(its parts: {', '.join(sorted(parts))})")

    @classmethod
    def paper_recipe(cls, **kwargs) -> "TrainSettings":
        """The paper's recipe (the baseline the default is measured against), with ``kwargs`` on top."""
        paper = dict(schedule="paper", optimizer="adam", weight_decay=0.0, grad_clip=0.0, ema_decay=0.0,
                     coarse_stages=False, curriculum=0.0, augment=False, bn_batches=0, warmup_steps=0, init="default",
                     temporal_residual=False)
        return cls(**{**paper, **kwargs})

    @property
    def bins(self) -> int:
        return 1 if self.model == "activeeventnet" else self.num_bins

    @property
    def uses_frames(self) -> bool:
        return self.modality != "events"

    @property
    def seeded(self) -> bool:
        """The classical-seeded network: batches carry seeds (``seed_method``), the loss is :func:`~._loss.seeded_loss`."""
        return self.model == "activeeventnet_plus_seeded"

    def build_model(self, in_channels: int = 3):
        """A freshly initialised network (weights from ``seed`` and ``init``, global RNG untouched)."""
        common = dict(max_disp=self.max_disp, cost_volume=self.cost_volume, conv=self.conv, in_channels=in_channels)
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(self.seed)
            if self.model == "activeeventnet":
                model = ActiveEventNet(**common)
            elif self.seeded:
                model = ActiveEventNetPlusSeeded(max_disp=self.max_disp, in_channels=in_channels,
                                                 num_bins=self.num_bins, temporal_cell=self.temporal_cell,
                                                 refine_width=self.refine_width, band_px=self.band_px)
            elif self.model == "activeeventnet_plus_fusion":
                model = ActiveEventNetPlusFusion(**common, temporal_cell=self.temporal_cell, num_bins=self.num_bins,
                                                 modality=self.modality, temporal_residual=self.temporal_residual)
            else:
                model = ActiveEventNetPlus(**common, temporal_cell=self.temporal_cell, num_bins=self.num_bins,
                                           temporal_residual=self.temporal_residual)
        return identity_init(model) if self.init == "identity" else model

    def to_json(self) -> str:
        return json.dumps(asdict(self))

    @classmethod
    def from_json(cls, text: str) -> "TrainSettings":
        data = json.loads(text)
        data.setdefault("init", "default")  # runs saved before identity_init existed started from PyTorch's
        if data.get("model") != "activeeventnet":  # a temporal cell: before the skip existed, without it
            data.setdefault("temporal_residual", False)
        for f in fields(cls):
            if isinstance(data.get(f.name), list):
                data[f.name] = tuple(tuple(v) if isinstance(v, list) else v for v in data[f.name])
        return cls(**data)


def parse_budget(text: str | None) -> tuple[int | None, float | None]:
    """``"500"`` / ``"500steps"`` → (500, None); ``"30m"`` / ``"2h"`` → (None, minutes)."""
    if text is None:
        return None, None
    t = str(text).strip().lower()
    try:
        if t.endswith("steps"):
            return int(t[:-5]), None
        if t.endswith("m"):
            return None, float(t[:-1])
        if t.endswith("h"):
            return None, 60.0 * float(t[:-1])
        return int(t), None
    except ValueError:
        raise ModelSettingsError(f"budget must look like '500', '500steps', '30m' or '2h', got {text!r}") from None


def _crop_at(settings: TrainSettings, step: int, frame: tuple[int, int], min_width: int) -> tuple[int, int]:
    h, w = next((h, w) for start, h, w in reversed(settings.crop_schedule) if step >= start)
    h = min(h, 16 * (frame[0] // 16))
    w = max(min(w, 16 * (frame[1] // 16)), min_width)
    if w > frame[1]:
        raise ModelSettingsError(f"frames {frame} are narrower than the {min_width} px the network needs (max_disp)")
    return h, w


def _usable(split: CachedSplit, settings: TrainSettings) -> np.ndarray:
    """Sample indices training draws from: all, less those with no frame yet for ``modality="frames"``."""
    if settings.uses_frames and not split.has_frames:
        raise ModelSettingsError(f"modality {settings.modality!r}: the cache holds no frames (precompute the "
                                 f"split with frame_rate_hz={settings.frame_rate_hz})")
    if settings.modality == "frames":
        usable = np.flatnonzero(np.isfinite(split.frame_age_us))
        if usable.size == 0:
            raise ModelSettingsError("modality 'frames': no sample has a frame at or before its label time")
        return usable
    return np.arange(len(split))


def _crop_schedule_at(settings: TrainSettings, size, min_width: int):
    """``step -> (h, w)``: the crop curriculum clipped to ``size`` (None: curriculum scenes, no frame limit)."""
    if size is None:
        size = (1 << 16, 1 << 16)
    return lambda step: _crop_at(settings, step, size, min_width)


def validation_samples(split: CachedSplit | None, settings: TrainSettings, *, crop=None,
                       real_seeds: CachedSeeds | None = None):
    """The fixed validation set: ``val_max_samples`` evenly spaced whole frames of ``split``, or (no
    split) as many curriculum scenes of ``crop``; a list of ``(left, right, gt, frames)``.

    The seeded network's frames carry a fixed seed: ``real_seeds``' (a matcher's answers for ``split``)
    when given, else a simulated one."""
    if split is None:
        return curriculum_validation_set(settings.val_max_samples, crop, num_bins=settings.bins, seed=settings.seed,
                                         settings=CurriculumSettings(max_disp=settings.max_disp), seeds=settings.seeded)
    usable = _usable(split, settings)
    ids = usable[np.unique(np.linspace(0, len(usable) - 1, min(len(usable), settings.val_max_samples)).round()
                           .astype(int))]
    out = []
    for i in ids:
        if settings.seeded:  # a fixed seed per validation frame
            left, right, gt = split.codes(int(i))
            if real_seeds is not None:
                seeds = dict(zip(("seed", "seed_confidence"),
                                 (torch.from_numpy(x)[None] for x in real_seeds.crop(int(i)))))
            else:
                seeds = seed_inputs(gt, left, np.random.default_rng([settings.seed, 2**31 - 2, int(i)]),
                                    max_disp=settings.max_disp)
            out.append((decode_paper_codes(left), decode_paper_codes(right), torch.from_numpy(np.array(gt)), seeds))
            continue
        parts = split.sample(int(i))
        frames = {}
        if len(parts) == 6:
            frames = {"frames_left": parts[3][None], "frames_right": parts[4][None], "frame_age_us": parts[5][None]}
        out.append((*parts[:3], frames))
    return out


@torch.no_grad()
def evaluate_samples(model, samples, settings: TrainSettings, device) -> float:
    """Mean per-sample EPE over finite ``0 < gt < max_disp`` (the last stage, eval mode)."""
    was_training = model.training
    model.eval()
    errors = []
    for left, right, gt, frames in samples:
        if settings.model == "activeeventnet":
            left, right = left[0], right[0]
        lp, top = pad_for_network(left[None].to(device), model.settings.num_disp)
        rp, _ = pad_for_network(right[None].to(device), model.settings.num_disp)
        extra = {k: (pad_for_network(v.to(device), model.settings.num_disp, value=math.nan if k == "seed" else 0.0)[0]
                     if v.ndim > 1 else v.to(device)) for k, v in frames.items()}  # padding is no seed, not 0 px
        pred = model(lp, rp, **extra)
        pred = (pred[0] if isinstance(pred, tuple) else pred)[0, top:, :gt.shape[1]].float().cpu()
        mask = torch.isfinite(gt) & (gt > 0) & (gt < settings.max_disp)
        if mask.any():
            errors.append(float((pred[mask] - gt[mask]).abs().mean()))
    model.train(was_training)
    return float(np.mean(errors)) if errors else math.nan


def evaluate_split(model, split: CachedSplit, settings: TrainSettings, device) -> float:
    """Mean per-frame EPE over finite ``0 < gt < max_disp`` on (a spaced subset of) ``split``."""
    return evaluate_samples(model, validation_samples(split, settings), settings, device)


def default_window(dataset_root) -> int:
    """Default ``window_us``: the median label spacing (µs) of the first ``dataset_root/train`` sequence."""
    from ..io.dataset import open_sequence

    first = sorted(p for p in (Path(dataset_root) / "train").iterdir() if p.is_dir() and not p.name.startswith("."))[0]
    times = open_sequence(first).label_times_us
    if times.size < 2:
        raise ModelSettingsError(f"{first}: fewer than 2 labels; pass window_us")
    return int(np.median(np.diff(times)))


def _save_checkpoint(path: Path, state: dict, settings: TrainSettings, precision: str):
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    torch.save({**state, "settings": settings.to_json(), "torch_rng": torch.get_rng_state(), "precision": precision,
                "cpu": cpu_info().describe()}, tmp)
    os.replace(tmp, path)


def _same_run(saved: TrainSettings, asked: TrainSettings) -> bool:
    """Settings of a checkpoint and of the resuming call agree (``precision="auto"`` matches any)."""
    if "auto" in (saved.precision, asked.precision):
        saved, asked = replace(saved, precision="auto"), replace(asked, precision="auto")
    return saved == asked


def _freeze_untrained(model, settings: TrainSettings) -> None:
    """Parameters outside ``settings.train_only``'s parts take no gradient (nothing frozen when it is empty)."""
    for name, p in model.named_parameters():
        p.requires_grad_(not settings.train_only or name.split(".")[0] in settings.train_only)


def _optimizer(model, settings: TrainSettings):
    """Adam or AdamW over the parameters that take a gradient."""
    trained = [(n, p) for n, p in model.named_parameters() if p.requires_grad]
    if settings.optimizer == "adam":
        return torch.optim.Adam([p for _, p in trained], lr=settings.lr, betas=(0.9, 0.999))
    decay = [p for n, p in trained if p.ndim > 1]  # no decay on BatchNorm and biases
    rest = [p for n, p in trained if p.ndim <= 1]
    return torch.optim.AdamW([{"params": decay, "weight_decay": settings.weight_decay},
                              {"params": rest, "weight_decay": 0.0}], lr=settings.lr, betas=(0.9, 0.999))


def _caches(settings: TrainSettings, dataset_root, cache_dir, rank: int, distributed: bool):
    """``(train split, val split, cache folder)``; all None for a curriculum-only run without a dataset."""
    if dataset_root is None:
        if settings.curriculum < 1:
            raise ModelSettingsError("dataset_root: required unless curriculum = 1 (random-dot scenes only)")
        return None, None, None
    window_us = settings.window_us or default_window(dataset_root)
    frame_key = f"-F{settings.frame_rate_hz:g}" if settings.uses_frames else ""
    cache = Path(cache_dir) if cache_dir else (Path(dataset_root) / ".cache" /
                                               f"{settings.representation}-w{window_us}-T{settings.bins}{frame_key}")
    if rank == 0:
        for split in ("train", "val"):
            precompute_split(dataset_root, split, cache, window_us=window_us, num_bins=settings.bins,
                             representation=settings.representation, frame_rate_hz=settings.frame_rate_hz)
    if distributed:
        torch.distributed.barrier()
    return CachedSplit(cache / "train"), CachedSplit(cache / "val"), cache


def _real_seeds(settings: TrainSettings, dataset_root, cache, rank: int, distributed: bool):
    """``(train seeds, val seeds)`` of a seeded run on a matcher's answers (:mod:`._seed_cache`), else ``(None, None)``."""
    if not settings.seeded or settings.seed_method == "simulated" or cache is None:
        return None, None
    if rank == 0:
        for split in ("train", "val"):
            precompute_seeds(dataset_root, split, cache / split, method=settings.seed_method,
                             max_disp=settings.max_disp)
    if distributed:
        torch.distributed.barrier()
    return tuple(CachedSeeds(seed_folder(cache / split, settings.seed_method, settings.max_disp))
                 for split in ("train", "val"))


def _teacher(settings: TrainSettings, student, device):
    """``(teacher network in eval mode without gradients, SHA-256 of its file)``, or ``(None, None)``."""
    if settings.teacher is None:
        return None, None
    path = Path(settings.teacher)
    if not path.is_file():
        raise ModelSettingsError(f"teacher: {path} is not a file (a seeded network's weights)")
    teacher = load_weights(path)
    if not isinstance(teacher, ActiveEventNetPlusSeeded):
        raise ModelSettingsError(f"teacher: {path} holds {type(teacher).__name__} weights, not a seeded network's")
    for name in ("max_disp", "num_bins", "in_channels"):
        if getattr(teacher.settings, name) != getattr(student.settings, name):
            raise ModelSettingsError(f"teacher: {path} has {name}={getattr(teacher.settings, name)}, the student "
                                     f"{getattr(student.settings, name)}")
    teacher.to(device).eval().requires_grad_(False)
    return teacher, hashlib.sha256(path.read_bytes()).hexdigest()


def _trim_log(path: Path, step: int) -> None:
    """Drop rows logged after the checkpoint a run resumes from."""
    if not path.is_file():
        return
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    with open(path, "w", newline="") as f:
        csv.writer(f).writerows([rows[0], *(r for r in rows[1:] if int(r[0]) <= step)] if rows else [])


METRIC_COLUMNS = ("step", "epoch", "lr", "loss", "loss0", "loss1", "loss2", "loss3", "crop_h", "crop_w", "step_s",
                  "grad_norm", "cpu_s", "val_epe")


def train(settings: TrainSettings, dataset_root, out_dir, *, cache_dir=None, budget_steps: int | None = None,
          budget_minutes: float | None = None, device: str = "auto", progress: bool | None = None,
          init_weights=None) -> dict:
    """Train (or resume) a run in ``out_dir``; returns a summary dict.

    Parameters
    ----------
    settings : TrainSettings
    dataset_root : path or None
        Dataset with ``train/`` and ``val/`` splits (``hybridstereo simulate-dataset``); the test
        split is never read. None: curriculum scenes only (``settings.curriculum == 1``), validated on
        ``val_max_samples`` fixed scenes of the first crop size.
    out_dir : path
        Run folder: ``checkpoint.pt`` (resumed automatically when present; loaded with
        ``weights_only=True``), ``metrics.csv`` (:data:`METRIC_COLUMNS`; ``cpu_s`` = process CPU
        seconds of the run so far), ``best.safetensors`` (lowest validation EPE), ``settings.json``.
    cache_dir : path, optional
        Precomputed representations (default ``dataset_root/.cache/<representation>-w<window>-T<bins>``,
        with ``-F<frame rate>`` when the modality uses frames).
    budget_steps, budget_minutes : optional
        Stop this run after so many steps / minutes (a checkpoint is written); the run can be resumed.
    device : str
        ``"auto"``: ``cuda:<LOCAL_RANK>`` when CUDA is available, else CPU.
    progress : bool or None
        tqdm bar (None: only on a terminal).
    init_weights : path, optional
        Fine-tuning: a weights file (:func:`~hybridstereo.learned.save_weights`) a *new* run starts from
        (fresh optimiser, step 0): every tensor whose name and shape match is copied (so ActiveEventNet+
        starts from ActiveEventNet's weights with only its temporal cell new; a seeded network's refinement
        narrower than the file's is narrowed to it, :mod:`._narrow`). Ignored when ``out_dir``
        holds a checkpoint (the checkpoint is resumed); the path and the tensors left at their
        initialisation are recorded in ``out_dir/init_weights.txt``.
    """
    from tqdm import tqdm

    world = int(os.environ.get("WORLD_SIZE", "1"))
    rank = int(os.environ.get("RANK", "0"))
    if device == "auto":
        device = f"cuda:{int(os.environ.get('LOCAL_RANK', '0'))}" if torch.cuda.is_available() else "cpu"
    device = torch.device(device)
    distributed = world > 1
    if distributed and not torch.distributed.is_initialized():
        torch.distributed.init_process_group("nccl" if device.type == "cuda" else "gloo")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    train_split, val_split, cache = _caches(settings, dataset_root, cache_dir, rank, distributed)
    train_seeds, val_seeds = _real_seeds(settings, dataset_root, cache, rank, distributed)
    model = settings.build_model(train_split.channels if train_split is not None else 3).to(device)
    _freeze_untrained(model, settings)
    optimizer = _optimizer(model, settings)
    average = WeightAverage(model, settings.ema_decay) if settings.ema_decay > 0 else None
    step, best, cpu_s = 0, math.inf, 0.0
    ckpt_path = out / CHECKPOINT
    ckpt = torch.load(ckpt_path, map_location=device, weights_only=True) if ckpt_path.is_file() else None
    if ckpt is not None and not _same_run(TrainSettings.from_json(ckpt["settings"]), settings):
        raise ModelSettingsError(f"{ckpt_path}: was trained with other settings ({ckpt['settings']}); "
                                 "use another out_dir or the same settings")
    if ckpt is not None and settings.curriculum > 0 and ckpt.get("curriculum_version") != CURRICULUM_VERSION:
        raise ModelSettingsError(f"{ckpt_path}: its curriculum scenes came from generator version "
                                 f"{ckpt.get('curriculum_version')}, this library makes version {CURRICULUM_VERSION}; "
                                 "a resumed run would see other data: start a new run (another out_dir)")
    # a resumed run keeps the precision it started with (an "auto" run started on an AMX machine stays
    # bf16, and one that cannot continue here says so)
    started = ckpt.get("precision", TrainSettings.from_json(ckpt["settings"]).precision) if ckpt else "auto"
    try:
        precision = resolve_precision(started if started != "auto" else settings.precision, device)
    except UnsupportedPrecisionError as exc:
        raise UnsupportedPrecisionError(f"{ckpt_path}: the run started in {started} and resumes in it; {exc}; "
                                        "or start a new run (another out_dir)") from None
    teacher, teacher_sha256 = _teacher(settings, model, device)
    if ckpt is not None:
        model.load_state_dict(ckpt["model"])
        optimizer.load_state_dict(ckpt["optimizer"])
        if average is not None:
            average.load_state_dict(ckpt["average"])
        if ckpt.get("teacher_sha256") != teacher_sha256:
            raise ModelSettingsError(f"{ckpt_path}: the run started with another teacher file than {settings.teacher} "
                                     "(its SHA-256 differs); restore that file or start a new run (another out_dir)")
        torch.set_rng_state(ckpt["torch_rng"])
        step, best, cpu_s = int(ckpt["step"]), float(ckpt["best_val_epe"]), float(ckpt.get("cpu_s", 0.0))
    elif init_weights is not None:
        left_out = transfer_weights(init_weights, model)
        if average is not None:
            average = WeightAverage(model, settings.ema_decay)
        if rank == 0:
            (out / "init_weights.txt").write_text(f"{Path(init_weights).resolve()}\n"
                                                  f"left at their initialisation: {len(left_out)} tensors "
                                                  f"{left_out[:20]}\n")
    if rank == 0:
        (out / "settings.json").write_text(settings.to_json())
    # the fusion leaves a branch unused (events-only or frames-only modality; a batch with no fresh frame)
    net = (torch.nn.parallel.DistributedDataParallel(
        model, find_unused_parameters=settings.model == "activeeventnet_plus_fusion") if distributed else model)
    min_width = 16 * math.ceil(model.settings.max_disp / 16)
    crop_at = _crop_schedule_at(settings, train_split.size if train_split is not None else None, min_width)
    batches = StepBatches(train_split, batch_size=settings.batch_size, num_bins=settings.bins, seed=settings.seed,
                          crop_at=crop_at, curriculum=settings.curriculum, augment=settings.augment,
                          curriculum_settings=CurriculumSettings(max_disp=settings.max_disp), total_steps=0,
                          usable=_usable(train_split, settings) if train_split is not None else None,
                          seeds=settings.seeded, real_seeds=train_seeds)
    n_real = batches.per_batch[0]
    per_epoch = max(1, len(batches.usable) // n_real) if n_real else 1
    total = settings.total_steps or settings.epochs * per_epoch
    batches.total_steps = total
    stop_at = total if budget_steps is None else min(total, step + budget_steps)
    t_start = last_ckpt = time.monotonic()
    cpu_start = time.process_time() - cpu_s
    validation = (validation_samples(val_split, settings, crop=crop_at(0), real_seeds=val_seeds)
                  if rank == 0 else None)

    def forward_loss(m, batch, distill=True):
        left, right, gt, _, _, frames = batch
        if settings.model == "activeeventnet":
            left, right = left[:, 0], right[:, 0]
        share = slice(rank, None, world)
        extra = {k: v[share].to(device) for k, v in frames.items()}
        left, right, gt = left[share].to(device), right[share].to(device), gt[share].to(device)
        with autocast:
            if settings.seeded:
                preds = m(left, right, stages="train", **extra)
                loss, terms = seeded_loss(preds, gt, max_disp=settings.max_disp)
                if teacher is not None and distill:
                    with torch.no_grad():
                        taught = teacher(left, right, **extra)[0]
                    loss = loss + settings.distill_weight * distillation_loss(preds[0], taught, gt,
                                                                              max_disp=settings.max_disp)
                return loss, terms
            preds = m(left, right, stages="train" if settings.coarse_stages else "all", **extra)
        return paper_loss(preds, gt, max_disp=settings.max_disp, weights=settings.stage_weights)

    def validate():
        validated = model if average is None else average.model
        if settings.bn_batches:  # fixed batches past the run's end: the same for every validation
            recalibrate_batchnorm(validated, (batches[total + j] for j in range(settings.bn_batches)),
                                  lambda m, batch: forward_loss(m, batch, distill=False))
        return evaluate_samples(validated, validation, settings, device), validated

    if rank == 0:
        _trim_log(out / METRICS, step)
    metrics = open(out / METRICS, "a", newline="") if rank == 0 else None
    writer = csv.writer(metrics) if metrics else None
    if writer and metrics.tell() == 0:
        writer.writerow(METRIC_COLUMNS)
    disable = (rank != 0) or (None if progress is None else not progress)  # None: only on a terminal
    bar = tqdm(total=total, initial=step, disable=disable, desc=settings.model, file=sys.stderr)
    autocast = torch.autocast(device.type, dtype=torch.bfloat16, enabled=precision == "bf16")
    last_loss = math.nan

    def state():
        return {"step": step, "curriculum_version": CURRICULUM_VERSION, "model": model.state_dict(),
                "optimizer": optimizer.state_dict(),
                "average": average.state_dict() if average is not None else {}, "best_val_epe": best,
                "teacher_sha256": teacher_sha256,
                "cpu_s": time.process_time() - cpu_start}

    try:
        model.train()
        while step < stop_at:
            if budget_minutes is not None and (time.monotonic() - t_start) / 60 >= budget_minutes:
                break
            t0 = time.monotonic()
            batch = batches[step]
            epoch, crop = batch[3], batch[4]
            lr = learning_rate(step, schedule=settings.schedule, lr=settings.lr, total_steps=total,
                               warmup_steps=settings.warmup_steps, epoch=epoch, lr_milestones=settings.lr_milestones,
                               lr_gamma=settings.lr_gamma)
            for group in optimizer.param_groups:
                group["lr"] = lr
            loss, stages = forward_loss(net, batch)
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            grad_norm = torch.nn.utils.clip_grad_norm_(model.parameters(),
                                                       settings.grad_clip if settings.grad_clip > 0 else math.inf)
            optimizer.step()
            if average is not None:
                average.update(model)
            step += 1
            last_loss = float(loss.detach())
            val = ""
            if step % settings.val_every == 0 or step == total:
                if rank == 0:
                    val_epe, validated = validate()
                    val = f"{val_epe:.4f}"
                    if val_epe < best:
                        best = val_epe
                        save_weights(validated, out / BEST, metadata={
                            "val_epe": val, "step": step, "train_settings": settings.to_json(),
                            "precision": precision, "cpu": cpu_info().describe()})
                    log.info("step %d/%d: validation EPE %.4f px (best %.4f, %s)", step, total, val_epe, best,
                             out / BEST)
                    model.train()
            if writer:
                writer.writerow([step, epoch, f"{lr:.3g}", f"{last_loss:.5f}", *(f"{s:.5f}" for s in stages),
                                 *crop, f"{time.monotonic() - t0:.3f}", f"{float(grad_norm):.3f}",
                                 f"{time.process_time() - cpu_start:.1f}", val])
                metrics.flush()
            bar.update(1)
            bar.set_postfix(loss=f"{last_loss:.3f}", crop=f"{crop[0]}x{crop[1]}")
            if rank == 0 and time.monotonic() - last_ckpt >= settings.checkpoint_every_s:
                _save_checkpoint(ckpt_path, state(), settings, precision)
                last_ckpt = time.monotonic()
                if disable or (disable is None and not sys.stderr.isatty()):  # off a terminal the log reports progress
                    log.info("step %d/%d: loss %.4f, lr %.3g, %.1f CPU-min; checkpoint %s", step, total, last_loss,
                             lr, (time.process_time() - cpu_start) / 60, ckpt_path)
        if rank == 0:
            _save_checkpoint(ckpt_path, state(), settings, precision)
    finally:
        bar.close()
        if metrics:
            metrics.close()
    return {"step": step, "total_steps": total, "last_loss": last_loss, "best_val_epe": best, "out_dir": str(out),
            "cache_dir": str(cache) if cache is not None else None, "precision": precision}
