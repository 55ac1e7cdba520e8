"""Training losses: the paper's stage-weighted SmoothL1 over valid ground truth, the seeded network's, and
distillation from a teacher network's answer."""

from __future__ import annotations

import torch
import torch.nn.functional as F


def paper_loss(predictions, gt, *, max_disp: int, weights=(0.5, 0.5, 0.7, 1.0)):
    """``Σ w_n SmoothL1(pred_n, gt)`` over finite ``0 < gt < max_disp``; ``[B, H, W]`` each. Returns (loss, per-stage)."""
    mask = torch.isfinite(gt) & (gt > 0) & (gt < max_disp)
    target = torch.nan_to_num(gt)[mask]
    if target.numel() == 0:  # keep every parameter in the graph (DDP) with a zero loss
        zero = sum(p.sum() for p in predictions) * 0.0
        return zero, [0.0] * len(predictions)
    stage = [F.smooth_l1_loss(p.float()[mask], target) for p in predictions]
    return sum(w * s for w, s in zip(weights, stage)), [float(s.detach()) for s in stage]


def seeded_loss(outputs, gt, *, max_disp: int, weights=(1.0, 0.2, 0.5, 0.1)):
    """Loss of the seeded network from its ``stages="train"`` outputs ``(disparity, confidence, coarse, band)``.

    ``w0·SmoothL1(disparity) + w1·SmoothL1(coarse) + w2·SmoothL1(band) + w3·BCE(confidence, |error| < 1 px)``
    over finite ``0 < gt < max_disp`` (the confidence target uses the detached error). Returns (loss, the four terms).
    """
    disparity, confidence, coarse, band = outputs
    mask = torch.isfinite(gt) & (gt > 0) & (gt < max_disp)
    if not mask.any():
        zero = sum(o.sum() for o in outputs) * 0.0
        return zero, [0.0] * 4
    target = torch.nan_to_num(gt)[mask]
    good = ((disparity.detach().float()[mask] - target).abs() < 1.0).float()
    terms = [F.smooth_l1_loss(disparity.float()[mask], target), F.smooth_l1_loss(coarse.float()[mask], target),
             F.smooth_l1_loss(band.float()[mask], target),
             F.binary_cross_entropy(confidence.float()[mask].clamp(1e-6, 1 - 1e-6), good)]
    return sum(w * t for w, t in zip(weights, terms)), [float(t.detach()) for t in terms]


def distillation_loss(disparity, teacher, gt, *, max_disp: int):
    """``SmoothL1(disparity, teacher)`` over the pixels the ground-truth terms read (finite ``0 < gt < max_disp``).

    ``disparity``: the student's answer, ``teacher``: a trained network's answer on the same input (px; no
    gradient), ``gt``: ``[B, H, W]`` each. The teacher also scores the pixels where it errs: the student learns
    the function that generalised, not only the labels (Hinton et al. 2015, for regression).
    """
    mask = torch.isfinite(gt) & (gt > 0) & (gt < max_disp) & torch.isfinite(teacher)
    if not mask.any():
        return disparity.sum() * 0.0
    return F.smooth_l1_loss(disparity.float()[mask], teacher.detach().float()[mask])
