"""Training loss: the paper's stage-weighted SmoothL1 over valid ground truth."""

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

