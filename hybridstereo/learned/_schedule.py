"""Optimisation schedule of a training run: learning rate by step, weight EMA, BatchNorm re-estimation.

``"cosine"`` (default): linear warm-up over ``warmup_steps``, then a cosine decay to
``lr · final_lr_fraction`` at the last step — sized in steps, so a run of a few thousand steps
decays fully (the paper's epoch milestones 10–16 are never reached in a CPU budget).
``"paper"``: the paper's constant lr halved at epochs ``lr_milestones``.
"""

from __future__ import annotations

import copy
import math

import torch
from torch import nn

SCHEDULES = ("cosine", "paper")


def learning_rate(step: int, *, schedule: str, lr: float, total_steps: int, warmup_steps: int = 0,
                  final_lr_fraction: float = 0.02, epoch: int = 0, lr_milestones=(), lr_gamma: float = 0.5) -> float:
    """Learning rate of optimiser step ``step`` (0-based)."""
    if schedule == "paper":
        return lr * lr_gamma ** sum(epoch >= m for m in lr_milestones)
    if step < warmup_steps:
        return lr * (step + 1) / warmup_steps
    progress = min(1.0, (step - warmup_steps) / max(1, total_steps - warmup_steps))
    floor = lr * final_lr_fraction
    return floor + (lr - floor) * 0.5 * (1.0 + math.cos(math.pi * progress))


class WeightAverage:
    """Exponential moving average of a model's parameters (buffers copied), for validation and export.

    ``decay`` per step; early steps use ``min(decay, (1 + n) / (10 + n))`` so the average is not
    dominated by the random initialisation.
    """

    def __init__(self, model: nn.Module, decay: float):
        self.decay = decay
        self.updates = 0
        self.model = copy.deepcopy(model).eval()
        for p in self.model.parameters():
            p.requires_grad_(False)

    @torch.no_grad()
    def update(self, model: nn.Module) -> None:
        self.updates += 1
        d = min(self.decay, (1 + self.updates) / (10 + self.updates))
        for avg, new in zip(self.model.parameters(), model.parameters()):
            avg.mul_(d).add_(new.detach(), alpha=1.0 - d)
        for avg, new in zip(self.model.buffers(), model.buffers()):
            avg.copy_(new)

    def state_dict(self) -> dict:
        return {"updates": self.updates, "model": self.model.state_dict()}

    def load_state_dict(self, state: dict) -> None:
        self.updates = int(state["updates"])
        self.model.load_state_dict(state["model"])


@torch.no_grad()
def recalibrate_batchnorm(model: nn.Module, batches, forward) -> nn.Module:
    """Re-estimate every BatchNorm's running mean/variance as the plain average over ``batches``.

    ``forward(model, batch)`` runs one batch; the model is in train mode meanwhile (statistics from
    the batch), then back in eval mode. Running statistics accumulated with momentum during training
    lag the weights; these match the weights that are validated or exported.
    """
    norms = [m for m in model.modules() if isinstance(m, (nn.BatchNorm1d, nn.BatchNorm2d, nn.BatchNorm3d))]
    saved = [m.momentum for m in norms]
    for m in norms:
        m.reset_running_stats()
        m.momentum = None  # cumulative average
    model.train()
    for batch in batches:
        forward(model, batch)
    for m, momentum in zip(norms, saved):
        m.momentum = momentum
    return model.eval()
