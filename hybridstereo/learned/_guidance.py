"""Guided stereo matching: Gaussian modulation around classical hints, at the output or the cost volume.

After Poggi et al., "Guided Stereo Matching" (CVPR 2019). At a pixel with a hint ``h`` of validity
``v ∈ [0, 1]`` the matching cost at every disparity ``d`` is multiplied by

    ``1 − v + v · k · exp(−(d − h)² / (2c²))``

which keeps the cost where there is no hint (``v = 0``: factor exactly 1), amplifies it by up to
``k`` at the hinted disparity and damps it away from it. It needs no retraining (the paper's
"guided without retraining" rows; training with guidance helps more).

Where it acts in ActiveEventNet: on the matching cost ``[B, D', H/4, W/4]`` the cost volume returns
(after its last BN + ReLU), before ``dres0``; so ``d`` and ``h`` are in 1/4-resolution disparity
units and ``k``, ``c`` are too (paper: ``k = 10``, ``c = 1``). The networks' heads take
``softmax(cost)`` (a higher cost is a likelier disparity), so the gain raises a hinted disparity
that already has a positive score; a score the ReLU has zeroed stays 0 (multiplicative guidance
cannot create evidence, only weigh it). ActiveEventNet+ modulates each bin's matching cost
(:attr:`GuidanceSettings.bins`).

Full-resolution hints are brought to the cost-volume grid by :func:`pool_hints`: disparity divided
by 4 and each 4×4 block reduced by the ``pooling`` rule (see :class:`GuidanceSettings`).

The same factor can act at the output instead (:attr:`GuidanceSettings.where`, the default): there it multiplies
the final full-resolution disparity probabilities, i.e. ``log(factor)`` is added to the logits before
the soft-argmin (:func:`output_prior`, width ``4c`` px). A confident hint then pulls the regressed
disparity to the network's evidence near the hint at that pixel, whatever the aggregation did with
the modulated cost (a trained hourglass can undo a modulation it never saw in training).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch

from .._errors import ShapeError
from ._errors import ModelSettingsError

POOLINGS = ("majority", "nearest")
GUIDED_STAGES = ("cost", "output", "both")
#: Smallest factor of :func:`output_prior` (a confident hint damps other disparities, never to zero).
PRIOR_FLOOR = 1e-4
GUIDED_BINS = ("all", "reference")
#: Resolution ratio between the input and the cost volume of both networks.
COST_STRIDE = 4


@dataclass(frozen=True)
class GuidanceSettings:
    """How hints modulate the cost volume.

    Attributes
    ----------
    k : float
        Peak gain of the Gaussian (paper: 10). ``k > 1`` raises the hinted disparity.
    c : float
        Width of the Gaussian in 1/4-resolution disparity units (paper: 1, i.e. 4 px at full resolution).
    pooling : str
        Rule that turns a 4×4 block of full-resolution hints into one cost-volume hint.
        ``"majority"`` (default): a confidence-weighted mode. Each valid hint (quarter-resolution
        value ``h_j``, confidence ``w_j``) is a candidate scored by the total confidence of the
        block's hints within ±0.5 of it (±2 px at full resolution); the best candidate wins (ties:
        the first in raster order), the block's hint is the confidence-weighted mean of the hints
        within ±0.5 of it and its validity their total confidence divided by the number of valid
        hints in the block. So a block whose hints agree keeps their confidence however sparse
        they are, and disagreement lowers it.
        ``"nearest"``: the valid hint nearest the block centre (ties: raster order), with its own
        confidence. Cheaper to reason about, ignores the rest of the block.
    min_confidence : float
        Hints whose confidence is below this are dropped before pooling (0 keeps every hint with a
        positive confidence).
    bins : str
        ActiveEventNet+ only, for hints given once per sample (``[B, H, W]``): ``"all"`` modulates
        every bin of the window with them (the scene moves little within T bins), ``"reference"``
        only the reference bin. Per-bin hints ``[B, T, H, W]`` are used as given.
    where : str
        Where the factor acts: ``"output"`` (default: the final disparity probabilities at full
        resolution, each pixel's own hint, width ``4c`` px; for ActiveEventNet+ the reference bin's
        hints), ``"cost"`` (the paper's place: the 1/4-resolution matching cost before aggregation,
        pooled hints) or ``"both"``. Measured with the shipped weights (benchmarks/guidance.py):
        ``"cost"`` made ActiveEventNet worse on 3 of 4 scenes, ``"output"`` better on all 4.
    """

    k: float = 10.0
    c: float = 1.0
    pooling: str = "majority"
    min_confidence: float = 0.0
    bins: str = "all"
    where: str = "output"

    def __post_init__(self):
        for name in ("k", "c", "min_confidence"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ModelSettingsError(f"{name} must be a finite number, got {value!r}")
        if self.k < 0:
            raise ModelSettingsError(f"k must be >= 0, got {self.k}")
        if self.c <= 0:
            raise ModelSettingsError(f"c must be > 0, got {self.c}")
        if not 0 <= self.min_confidence <= 1:
            raise ModelSettingsError(f"min_confidence must be in [0, 1], got {self.min_confidence}")
        if self.pooling not in POOLINGS:
            raise ModelSettingsError(f"pooling must be one of {POOLINGS}, got {self.pooling!r}")
        if self.bins not in GUIDED_BINS:
            raise ModelSettingsError(f"bins must be one of {GUIDED_BINS}, got {self.bins!r}")
        if self.where not in GUIDED_STAGES:
            raise ModelSettingsError(f"where must be one of {GUIDED_STAGES}, got {self.where!r}")


def check_guidance(guidance) -> GuidanceSettings:
    """``guidance`` as settings (None → the paper's defaults)."""
    if guidance is None:
        return GuidanceSettings()
    if not isinstance(guidance, GuidanceSettings):
        raise ModelSettingsError(f"guidance must be a GuidanceSettings or None, got {type(guidance).__name__}")
    return guidance


def check_hints(hints, hint_confidence, shape: tuple[int, ...], layout: str):
    """Check hint tensors against the expected ``shape``; returns ``(hints, confidence or None)``."""
    if hint_confidence is not None and hints is None:
        raise ShapeError("hint_confidence: given without hints")
    out = []
    for name, x in (("hints", hints), ("hint_confidence", hint_confidence)):
        if x is None:
            out.append(None)
            continue
        if not isinstance(x, torch.Tensor):
            raise ShapeError(f"{name}: expected a torch.Tensor {layout}, found {type(x).__name__}")
        if not x.is_floating_point():
            raise ShapeError(f"{name}: expected a floating-point tensor (NaN = no hint), found dtype {x.dtype}")
        if tuple(x.shape) != tuple(shape):
            raise ShapeError(f"{name}: expected shape {tuple(shape)} {layout}, found {tuple(x.shape)}")
        out.append(x)
    conf = out[1]
    if conf is not None:
        finite = conf[torch.isfinite(conf)]
        if finite.numel() and (finite.min() < 0 or finite.max() > 1):
            raise ShapeError(f"hint_confidence: expected values in [0, 1], found {float(finite.min()):g} … "
                             f"{float(finite.max()):g}")
    return out[0], conf


def _blocks(x: torch.Tensor) -> torch.Tensor:
    """``[B, H, W]`` → ``[B, H/4, W/4, 16]`` (each 4×4 block in raster order)."""
    b, h, w = x.shape
    s = COST_STRIDE
    return x.reshape(b, h // s, s, w // s, s).permute(0, 1, 3, 2, 4).reshape(b, h // s, w // s, s * s)


def pool_hints(hints: torch.Tensor, confidence: torch.Tensor | None = None, *, max_disp: float,
               pooling: str = "majority", min_confidence: float = 0.0) -> tuple[torch.Tensor, torch.Tensor]:
    """Full-resolution hints → cost-volume hints (1/4 resolution, disparity / 4) and their validity.

    Parameters
    ----------
    hints : Tensor, shape (B, H, W)
        Disparity in full-resolution pixels; NaN (or outside ``[0, max_disp)``) = no hint. H and W
        multiples of 4.
    confidence : Tensor, shape (B, H, W), optional
        In [0, 1]; None = 1 for every hint. NaN counts as 0.
    max_disp : float
        The network's disparity range (px); hints outside it are dropped.
    pooling : {"majority", "nearest"}
        See :class:`GuidanceSettings`.
    min_confidence : float
        Hints with a lower confidence are dropped.

    Returns
    -------
    hints_q : Tensor, shape (B, H/4, W/4)
        Hint in 1/4-resolution disparity units (0 where there is none).
    validity : Tensor, shape (B, H/4, W/4)
        In [0, 1]; 0 where the block has no hint.
    """
    if pooling not in POOLINGS:
        raise ModelSettingsError(f"pooling must be one of {POOLINGS}, got {pooling!r}")
    if hints.ndim != 3 or hints.shape[-1] % COST_STRIDE or hints.shape[-2] % COST_STRIDE:
        raise ShapeError(f"hints: expected [B, H, W] with H, W multiples of {COST_STRIDE}, found {tuple(hints.shape)}")
    h = hints.float()
    w = torch.ones_like(h) if confidence is None else torch.nan_to_num(confidence.float(), nan=0.0)
    valid = torch.isfinite(h) & (h >= 0) & (h < max_disp) & (w > 0) & (w >= min_confidence)
    w = torch.where(valid, w, torch.zeros_like(w))
    hq = torch.where(valid, h, torch.zeros_like(h)) / COST_STRIDE
    hb, wb, vb = _blocks(hq), _blocks(w), _blocks(valid)
    if pooling == "nearest":
        centre = (COST_STRIDE - 1) / 2
        yy, xx = torch.meshgrid(torch.arange(COST_STRIDE), torch.arange(COST_STRIDE), indexing="ij")
        dist = ((yy - centre) ** 2 + (xx - centre) ** 2).flatten().double()
        rank = torch.argsort(torch.argsort(dist + torch.arange(dist.numel()) * 1e-6))  # raster order breaks ties
        priority = (dist.numel() - rank).to(h.device).float() * vb
        pick = priority.argmax(dim=-1, keepdim=True)
        return hb.gather(-1, pick).squeeze(-1), wb.gather(-1, pick).squeeze(-1)
    near = (hb.unsqueeze(-1) - hb.unsqueeze(-2)).abs() <= 0.5  # [.., i, j]: hint j within ±0.5 of candidate i
    near = near & vb.unsqueeze(-1) & vb.unsqueeze(-2)
    score = (near * wb.unsqueeze(-2)).sum(-1)  # total confidence supporting candidate i
    best = score.argmax(dim=-1, keepdim=True)
    winners = near.gather(-2, best.unsqueeze(-1).expand(*best.shape, near.shape[-1])).squeeze(-2)
    support = (winners * wb).sum(-1)
    n_valid = vb.sum(-1)
    hint = (winners * wb * hb).sum(-1) / support.clamp_min(1e-12)
    validity = torch.where(n_valid > 0, support / n_valid.clamp_min(1), torch.zeros_like(support))
    return torch.where(support > 0, hint, torch.zeros_like(hint)), validity


def modulate_cost(cost: torch.Tensor, hints_q: torch.Tensor, validity: torch.Tensor, *, k: float = 10.0,
                  c: float = 1.0) -> torch.Tensor:
    """Gaussian modulation of a cost volume (Poggi et al. 2019), out of place.

    ``cost[b, d, y, x] · (1 − v + v·k·exp(−(d − h)²/(2c²)))`` with ``h = hints_q[b, y, x]``,
    ``v = validity[b, y, x]``; where ``v = 0`` the cost is returned unchanged (bit for bit).

    Parameters
    ----------
    cost : Tensor, shape (B, D, h, w)
        Disparity ``d`` is the index along axis 1.
    hints_q, validity : Tensor, shape (B, h, w)
        Hints in the units of ``d`` and their validity in [0, 1] (e.g. from :func:`pool_hints`).
    k, c : float
        Gain and width (paper: 10 and 1).

    Returns
    -------
    Tensor, shape (B, D, h, w), dtype of ``cost``
    """
    if cost.ndim != 4 or hints_q.shape != (cost.shape[0], *cost.shape[2:]) or validity.shape != hints_q.shape:
        raise ShapeError(f"modulate_cost: expected cost [B, D, h, w] and hints/validity [B, h, w], found "
                         f"{tuple(cost.shape)}, {tuple(hints_q.shape)}, {tuple(validity.shape)}")
    d = torch.arange(cost.shape[1], device=cost.device, dtype=torch.float32).reshape(1, -1, 1, 1)
    v = validity.float().unsqueeze(1)
    h = torch.where(v > 0, hints_q.float().unsqueeze(1), torch.zeros_like(v))
    factor = 1 - v + v * k * torch.exp(-((d - h) ** 2) / (2 * c * c))
    factor = torch.where(v > 0, factor, torch.ones_like(factor))
    return cost * factor.to(cost.dtype)


def output_prior(hints: torch.Tensor, confidence: torch.Tensor | None, *, max_disp: int, k: float = 10.0,
                 c: float = 1.0, min_confidence: float = 0.0) -> torch.Tensor | None:
    """Log of the guidance factor at full resolution, to be added to the final logits.

    Parameters
    ----------
    hints : Tensor, shape (B, H, W)
        Disparity hints in px (NaN, or outside ``[0, max_disp)``: none).
    confidence : Tensor, shape (B, H, W), optional
        Validity ``v`` in [0, 1] (None: 1; NaN: 0). Hints below ``min_confidence`` are dropped.
    max_disp : int
        Number of disparities of the network's output (px).
    k, c : float
        Gain and width as in :class:`GuidanceSettings`; ``c`` is in 1/4-resolution units, so the
        Gaussian's width here is ``4c`` px.

    Returns
    -------
    Tensor, shape (B, max_disp, H, W), float32, or None
        ``log(max(1 − v + v·k·exp(−(d − h)²/(2(4c)²)), PRIOR_FLOOR))``; exactly 0 where there is no hint;
        None when no pixel has one (the unguided output, bit for bit).
    """
    h = hints.float()
    v = torch.ones_like(h) if confidence is None else torch.nan_to_num(confidence.float(), nan=0.0)
    valid = torch.isfinite(h) & (h >= 0) & (h < max_disp) & (v > 0) & (v >= min_confidence)
    if not torch.jit.is_tracing() and not bool(valid.any()):
        return None
    v = torch.where(valid, v, torch.zeros_like(v)).unsqueeze(1)
    h = torch.where(valid, h, torch.zeros_like(h)).unsqueeze(1)
    d = torch.arange(max_disp, device=h.device, dtype=torch.float32).reshape(1, -1, 1, 1)
    sigma = c * COST_STRIDE
    factor = 1 - v + v * k * torch.exp(-((d - h) ** 2) / (2 * sigma * sigma))
    log_factor = torch.log(factor.clamp_min(PRIOR_FLOOR))
    return torch.where(v > 0, log_factor, torch.zeros_like(log_factor))


def prepare_guide(hints, hint_confidence, settings: GuidanceSettings, max_disp: float):
    """Pooled ``(hints_q, validity)`` from checked full-resolution tensors, or None without hints."""
    if hints is None:
        return None
    return pool_hints(hints, hint_confidence, max_disp=max_disp, pooling=settings.pooling,
                      min_confidence=settings.min_confidence)


HINT_METHODS = ("census_pattern", "census", "sgbm")


def classical_hints(left, right, times_us, window_us: int, *, method: str = "census_pattern", max_disp: int = 96,
                    f_mod=None, **kwargs):
    """Disparity hints and their confidence from the classical track, for guided prediction.

    Parameters
    ----------
    left, right : EventStream
    times_us : int or array_like of int
        Bin end times (µs), as for :func:`predict`.
    window_us : int
        Bin length (µs).
    method : {"census_pattern", "census", "sgbm"}
        ``"census_pattern"``: :func:`hybridstereo.classical.pattern_sgm` (census SGM on lock-in
        pattern images; answers only where the projector's dots are seen, needs the 0.5 s before
        each bin for the projector phase); ``"census"``: :func:`~hybridstereo.classical.census_sgm`
        on count images; ``"sgbm"``: OpenCV :func:`~hybridstereo.classical.sgm`.
    max_disp : int
        Search range of the classical matcher (px; 96 covers the DAVIS346 rig beyond 0.21 m).
    f_mod : float, optional
        ``"census_pattern"`` only: the projector frequency (Hz); None estimates it from the events.
    **kwargs
        Passed on to the matcher.

    Returns
    -------
    hints : ndarray, shape (H, W) or (N, H, W), float32
        Disparity in px, NaN where the matcher gives no answer.
    confidence : ndarray, same shape, float32
        The matcher's confidence in [0, 1] (NaN where there is no hint).
    """
    from .. import classical

    if method not in HINT_METHODS:
        raise ModelSettingsError(f"method must be one of {HINT_METHODS}, got {method!r}")
    if f_mod is not None and method != "census_pattern":
        raise ModelSettingsError(f"f_mod is used by method='census_pattern' only, not {method!r}")
    if method == "census_pattern":
        disp, conf = classical.pattern_sgm(left, right, times_us, window_us, f_mod=f_mod, max_disp=max_disp,
                                           return_confidence=True, **kwargs)
    else:
        matcher = classical.census_sgm if method == "census" else classical.sgm
        disp, conf = matcher(left, right, times_us=times_us, window_us=window_us, max_disp=max_disp,
                             return_confidence=True, **kwargs)
    shape = (*np.shape(times_us), *left.shape) if np.ndim(times_us) else tuple(left.shape)
    disp = np.asarray(disp, dtype=np.float32).reshape(shape)
    conf = np.clip(np.asarray(conf, dtype=np.float32).reshape(shape), 0.0, 1.0)
    conf[~np.isfinite(disp)] = np.nan
    return disp, conf
