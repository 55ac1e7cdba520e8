"""Simulated classical seeds for training the seeded network on any sample with dense ground truth.

A classical matcher (census_pattern, census, SGBM) answers near texture, is accurate to a fraction
of a pixel where it answers, fattens foreground objects by part of its window at depth edges, and
makes a few gross errors; its confidence is informative but not a proof. :func:`simulate_seed`
draws such a map from the ground truth and the left view's events, with every rate drawn per sample
from :class:`SeedSettings`, so the network learns to correct and complete a seed rather than one
matcher's exact habits. Real matcher seeds (for the seed-method ablation) are computed from event
streams instead.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage


@dataclass(frozen=True)
class SeedSettings:
    """Ranges simulated seeds are drawn from (each sample draws its own values).

    Attributes
    ----------
    reach_px : (int, int)
        Texture reach of the matcher's window: pixels within this many px of a left event can be answered.
    answered : (float, float)
        Fraction of the reachable pixels that get an answer.
    noise_px : (float, float)
        Standard deviation of the answer's error (px).
    outliers : (float, float)
        Fraction of answers replaced by a uniform value in ``[0, max_disp)``.
    fattening_px : (int, int)
        Foreground fattening: answers take the largest ground truth within this many px along the row.
    """

    reach_px: tuple = (0, 3)
    answered: tuple = (0.3, 0.95)
    noise_px: tuple = (0.05, 0.5)
    outliers: tuple = (0.0, 0.08)
    fattening_px: tuple = (0, 3)


def simulate_seed(gt: np.ndarray, left_codes: np.ndarray, rng: np.random.Generator, *, max_disp: int,
                  settings: SeedSettings = SeedSettings()) -> tuple[np.ndarray, np.ndarray]:
    """A classical-looking seed and its confidence, both ``[H, W]`` float32 (NaN = no answer).

    Parameters
    ----------
    gt : ndarray, shape (H, W)
        Dense ground-truth disparity (px; NaN where unknown: never answered).
    left_codes : ndarray, shape (T, H, W) or (H, W)
        The left view's paper-image codes (> 0 at events); the last bin is the label's.
    """
    events = (left_codes[-1] if left_codes.ndim == 3 else left_codes) > 0
    reach = int(rng.integers(settings.reach_px[0], settings.reach_px[1] + 1))
    reachable = ndimage.binary_dilation(events, iterations=reach) if reach else events
    answered = reachable & np.isfinite(gt) & (rng.random(gt.shape) < rng.uniform(*settings.answered))
    fatten = int(rng.integers(settings.fattening_px[0], settings.fattening_px[1] + 1))
    base = np.nan_to_num(gt, nan=0.0)
    if fatten:
        base = ndimage.maximum_filter1d(base, size=2 * fatten + 1, axis=1)
    seed = base + rng.normal(0.0, rng.uniform(*settings.noise_px), gt.shape)
    wrong = rng.random(gt.shape) < rng.uniform(*settings.outliers)
    seed = np.where(wrong, rng.uniform(0, max_disp, gt.shape), seed)
    error = np.abs(seed - np.nan_to_num(gt, nan=0.0))
    # confidence: high where the answer is good, lower where it is off, with noise (never a proof)
    confidence = np.clip(np.exp(-error / 2.0) * rng.uniform(0.6, 1.0, gt.shape) + rng.normal(0, 0.1, gt.shape), 0, 1)
    seed = np.where(answered, seed, np.nan).astype(np.float32)
    return seed, np.where(answered, confidence, np.nan).astype(np.float32)
