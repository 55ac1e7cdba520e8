"""The public face of training and dataset caching.

What ``hybridstereo train`` uses, for scripts that drive training themselves:

- the run: :class:`TrainSettings`, :func:`train`, :func:`parse_budget` (``--budget``), :func:`default_window`
  (the ``window_us`` a run takes when its settings leave it unset);
- the precomputed caches: :func:`precompute_split` / :class:`CachedSplit` (a split's representations and
  ground-truth disparity), :func:`precompute_seeds` / :class:`CachedSeeds` / :func:`seed_folder` (classical
  seeds for the seeded network);
- batches and losses: :class:`StepBatches`, :func:`paper_loss`, :func:`seeded_loss`;
- random-dot curriculum scenes: :class:`CurriculumSettings`, :func:`render_pair`, with
  :func:`decode_paper_codes` / :func:`paper_palette` turning their paper-image codes into network input;
- initialisation: :func:`identity_init`;
- validation: :func:`validation_samples` (the fixed frames a run validates on), :func:`evaluate_samples`
  (their mean EPE), :func:`recalibrate_batchnorm` (the statistics validated and exported weights carry).

Not imported by :mod:`hybridstereo.learned` itself (import ``hybridstereo.learned.training``).
"""

from ._curriculum import CurriculumSettings, render_pair
from ._data import CachedSplit, decode_paper_codes, paper_palette, precompute_split
from ._init import identity_init
from ._loss import paper_loss, seeded_loss
from ._samples import StepBatches
from ._schedule import recalibrate_batchnorm
from ._seed_cache import CachedSeeds, precompute_seeds, seed_folder
from ._train import TrainSettings, default_window, evaluate_samples, parse_budget, train, validation_samples

__all__ = ["CachedSeeds", "CachedSplit", "CurriculumSettings", "StepBatches", "TrainSettings", "decode_paper_codes",
           "default_window", "evaluate_samples", "identity_init", "paper_loss", "paper_palette", "parse_budget",
           "precompute_seeds", "precompute_split", "recalibrate_batchnorm", "render_pair", "seed_folder",
           "seeded_loss", "train", "validation_samples"]
