"""Training batches by step: a ``torch.utils.data.Dataset`` whose item ``k`` is the whole batch of step ``k``.

Each batch mixes samples of the precomputed split (random crops, augmented) and curriculum scenes
(:mod:`._curriculum`, rendered at the crop size) in the proportion ``curriculum``. Every random choice
is a pure function of ``(seed, step)``, so a resumed run sees exactly the batches of an
uninterrupted one, and a ``DataLoader`` with workers may prefetch them in any order.

Augmentations (paper-image caches only; they act on the class codes 0 white, 1 ON, 2 OFF and keep
the epipolar geometry): polarity swap (both views, every bin), missed events and noise events and
hot pixels (each camera on its own), and a left-right swap with a horizontal flip (the new left view
is the mirrored right view; its disparity is the old left disparity splatted into the right view with
a z-buffer, NaN where nothing lands).

With ``seeds=True`` (the seeded network) every sample also gets a classical seed and its confidence,
passed to the model as the ``seed`` / ``seed_confidence`` keyword arguments: a real matcher's answer
cropped from ``real_seeds`` (:class:`~._seed_cache.CachedSeeds`) when given — then the left-right
swap is off, since the matcher answered for the left view only — else a simulated one
(:func:`~._seeds.simulate_seed`, from the ground truth and left events; always for curriculum scenes).
"""

from __future__ import annotations

import math

import numpy as np
import torch
from torch.utils.data import Dataset

from ._curriculum import CurriculumSettings, render_pair
from ._data import CachedSplit, decode_paper_codes, paper_palette
from ._errors import ModelSettingsError
from ._seeds import simulate_seed


def right_view_disparity(disparity: np.ndarray) -> np.ndarray:
    """Right-view disparity ``[H, W]`` from the left one: each left pixel lands at ``x − d`` (nearest wins)."""
    height, width = disparity.shape
    out = np.full((height, width), -np.inf, dtype=np.float32)
    ys, xs = np.nonzero(np.isfinite(disparity))
    d = disparity[ys, xs]
    xr = np.rint(xs - d).astype(np.int64)
    ok = (xr >= 0) & (xr < width)
    np.maximum.at(out, (ys[ok], xr[ok]), d[ok])
    out[~np.isfinite(out)] = np.nan
    return out


def augment_codes(left: np.ndarray, right: np.ndarray, disparity: np.ndarray, rng: np.random.Generator, *,
                  mirror: bool = True):
    """Augmented copies of one sample's codes ``[T, H, W]`` uint8 and disparity ``[H, W]`` (see module).

    ``mirror=False`` never swaps the views (the random draw is still made, so the other draws stay the same).
    """
    left, right, disparity = left.copy(), right.copy(), disparity.copy()
    if rng.random() < 0.5:  # polarity swap: ON <-> OFF, a flip of the projector's phase
        swap = np.array([0, 2, 1], dtype=np.uint8)
        left, right = swap[left], swap[right]
    for codes in (left, right):
        miss = rng.uniform(0.0, 0.15)
        lost = (codes > 0) & (rng.random(codes.shape) < miss)
        codes[lost] = 0
        noise = rng.uniform(0.0, 0.01)
        spurious = rng.random(codes.shape) < noise
        codes[spurious] = rng.integers(1, 3, int(spurious.sum()), dtype=np.uint8)
        n_hot = int(rng.integers(0, 4))
        codes[:, rng.integers(0, codes.shape[1], n_hot), rng.integers(0, codes.shape[2], n_hot)] = \
            rng.integers(1, 3, n_hot, dtype=np.uint8)
    if rng.random() < 0.5 and mirror:  # mirror the rig: left <- flipped right, disparity seen from the right camera
        left, right = right[..., ::-1].copy(), left[..., ::-1].copy()
        disparity = right_view_disparity(disparity)[:, ::-1].copy()
    return left, right, disparity


class StepBatches(Dataset):
    """Item ``step`` = ``(left, right, gt, epoch, crop, frames)`` of that optimiser step.

    ``left``/``right``: ``[B, T, C, h, w]`` float32 network inputs (for paper images the
    ImageNet-normalised colours), ``gt``: ``[B, h, w]`` float32 (NaN invalid), ``frames``: the
    fusion's keyword arguments (``{}`` without frames; frame caches are not augmented). A curriculum
    scene beside a frames cache has no APS frame: zero frames with an infinite age, as the cache
    stores a label before the first frame, so it trains the fusion's events-only path. ``split`` may
    be None for a curriculum-only run (``curriculum = 1``).

    Parameters
    ----------
    split : CachedSplit or None
    batch_size, num_bins, seed : int
    crop_at : callable
        ``crop_at(step) -> (h, w)`` (multiples of 16).
    curriculum : float
        Fraction of each batch drawn from curriculum scenes (rounded per step, stochastically).
    augment : bool
        Augment paper-image samples (caches of other representations or with frames are used as stored).
    curriculum_settings : CurriculumSettings
    total_steps : int
    usable : ndarray, optional
        Indices of ``split`` to draw from (default: all).
    seeds : bool
        Add seeds (paper-image caches and curriculum scenes only).
    real_seeds : CachedSeeds, optional
        A matcher's precomputed answers for ``split`` (seeds of split samples; curriculum scenes stay simulated).
    """

    def __init__(self, split: CachedSplit | None, *, batch_size: int, num_bins: int, seed: int, crop_at,
                 curriculum: float, augment: bool, curriculum_settings: CurriculumSettings, total_steps: int,
                 usable: np.ndarray | None = None, seeds: bool = False, real_seeds=None):
        if split is None and curriculum < 1.0:
            raise ModelSettingsError("a run without a dataset trains on curriculum scenes only (curriculum = 1)")
        if seeds and split is not None and (not split.paper or split.has_frames):
            raise ModelSettingsError("seeds: simulated seeds need a paper-image cache without frames")
        if real_seeds is not None and (not seeds or split is None or len(real_seeds) != len(split)):
            raise ModelSettingsError("real_seeds: need seeds=True and one seed per sample of split")
        self.seeds, self.real_seeds = seeds, real_seeds
        self.split, self.batch_size, self.num_bins, self.seed = split, batch_size, num_bins, seed
        self.crop_at, self.curriculum, self.augment = crop_at, curriculum, augment
        self.curriculum_settings, self.total_steps = curriculum_settings, total_steps
        self.usable = (np.arange(len(split)) if usable is None else usable) if split is not None else None
        self.palette = paper_palette()

    def __len__(self) -> int:
        return self.total_steps

    @property
    def per_batch(self) -> tuple[int, int]:
        """``(split samples, curriculum scenes)`` in every batch."""
        n_curriculum = self.batch_size if self.split is None else int(round(self.batch_size * self.curriculum))
        return self.batch_size - n_curriculum, n_curriculum

    def epoch_of(self, step: int) -> int:
        """Passes over the split completed before ``step`` (0 for a curriculum-only run)."""
        n_real = self.per_batch[0]
        return (step * n_real) // len(self.usable) if n_real else 0

    def _decode(self, codes: np.ndarray) -> torch.Tensor:
        return decode_paper_codes(codes, self.palette)

    def _split_sample(self, position: int, crop, rng):
        n = len(self.usable)
        epoch, k = divmod(position, n)
        index = int(self.usable[np.random.default_rng([self.seed, epoch]).permutation(n)[k]])
        height, width = self.split.size
        y0, x0 = int(rng.integers(0, height - crop[0] + 1)), int(rng.integers(0, width - crop[1] + 1))
        if not self.split.paper or self.split.has_frames:  # frames stay paired: no code augmentation
            return self.split.sample(index, crop=crop, offset=(y0, x0))
        left, right, gt = self.split.codes(index, crop=crop, offset=(y0, x0))
        real = None if self.real_seeds is None else self.real_seeds.crop(index, crop=crop, offset=(y0, x0))
        if self.augment:
            left, right, gt = augment_codes(left, right, gt, rng, mirror=real is None)
        return self._with_seed(left, right, np.ascontiguousarray(gt, np.float32), rng, real)

    def _with_seed(self, left_codes, right_codes, gt, rng, real=None):
        """Decoded sample ``(left, right, gt[, seed, seed_confidence])`` from codes (``real``: a cropped real seed)."""
        out = (self._decode(left_codes), self._decode(right_codes), torch.from_numpy(gt))
        if not self.seeds:
            return out
        seed, confidence = real if real is not None else simulate_seed(gt, left_codes, rng,
                                                                       max_disp=self.curriculum_settings.max_disp)
        return (*out, torch.from_numpy(seed), torch.from_numpy(confidence))

    @staticmethod
    def _no_frames(crop):
        """A sample's frame pair and age when it has no frame: zero frames ``[1, h, w]``, age ∞ µs."""
        from ._fusion import frames_to_tensor

        blank = frames_to_tensor(np.zeros(tuple(crop), dtype=np.uint8))[0]
        return blank, blank.clone(), torch.tensor(float("inf"), dtype=torch.float32)

    def __getitem__(self, step: int):
        step = int(step)
        rng = np.random.default_rng([self.seed, step, 11])
        crop = self.crop_at(step)
        n_real, n_curriculum = self.per_batch
        samples = [self._split_sample(step * n_real + k, crop, rng) for k in range(n_real)]
        for _ in range(n_curriculum):
            left, right, gt = render_pair(rng, *crop, num_bins=self.num_bins, settings=self.curriculum_settings)
            samples.append(self._with_seed(left, right, gt, rng))
            if self.split is not None and self.split.has_frames:
                samples[-1] = (*samples[-1], *self._no_frames(crop))
        columns = [torch.stack(x) for x in zip(*samples)]
        frames = {}
        if self.seeds:
            frames = dict(zip(("seed", "seed_confidence"), columns[3:]))
        elif len(columns) == 6:
            frames = dict(zip(("frames_left", "frames_right", "frame_age_us"), columns[3:]))
        return (*columns[:3], self.epoch_of(step), crop, frames)


def seed_inputs(gt: np.ndarray, left_codes: np.ndarray, rng: np.random.Generator, *, max_disp: int) -> dict:
    """A simulated seed as the seeded network's keyword inputs: ``seed``, ``seed_confidence`` ``[1, h, w]``."""
    seed, confidence = simulate_seed(gt, left_codes, rng, max_disp=max_disp)
    return {"seed": torch.from_numpy(seed)[None], "seed_confidence": torch.from_numpy(confidence)[None]}


def curriculum_validation_set(count: int, crop, *, num_bins: int, seed: int, settings: CurriculumSettings,
                              seeds: bool = False):
    """``count`` fixed curriculum scenes ``[(left [T, 3, h, w], right, gt [h, w], extra)]`` (seeds apart from
    training); ``extra`` holds the simulated ``seed`` / ``seed_confidence`` ``[1, h, w]`` with ``seeds=True``, else {}."""
    palette = paper_palette()
    out = []
    for i in range(count):
        rng = np.random.default_rng([seed, 2**31 - 1, i])
        left, right, gt = render_pair(rng, *crop, num_bins=num_bins, settings=settings)
        extra = seed_inputs(gt, left, rng, max_disp=settings.max_disp) if seeds else {}
        out.append((decode_paper_codes(left, palette), decode_paper_codes(right, palette), torch.from_numpy(gt), extra))
    return out
