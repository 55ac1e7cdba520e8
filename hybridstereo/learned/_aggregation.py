"""2-D cost aggregation, heads and soft-argmin regression of ActiveEventNet (DESIGN §6 steps 4–5).

Widths derive from the number of 1/4-resolution disparities ``D' = max_disp / 4`` (48 for the
paper's 192); nothing here is tied to 48.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from ._blocks import BLOCKS, conv_bn
from ._fused_regression import fused_soft_argmin_x4


class Hourglass(nn.Module):
    """Encoder–decoder over ``[B, C, h, w]`` (h, w multiples of 4), expansion 2.

    Encoder C→2C (stride 2), 2C→2C, 2C→4C (stride 2), 4C→4C; decoder ConvTranspose 4C→2C (+BN) plus
    a block over the encoder's 2C stage, ReLU; ConvTranspose 2C→C (+BN) plus a block over the input, ReLU.
    """

    def __init__(self, channels: int, *, conv: str = "mobilenet"):
        super().__init__()
        v2 = BLOCKS[conv][0]
        c = channels
        self.encoder = nn.ModuleList([v2(c, 2 * c, stride=2, expansion=2), v2(2 * c, 2 * c, expansion=2),
                                      v2(2 * c, 4 * c, stride=2, expansion=2), v2(4 * c, 4 * c, expansion=2)])
        self.up = nn.ModuleList([
            nn.Sequential(nn.ConvTranspose2d(a, b, 3, stride=2, padding=1, output_padding=1, bias=False),
                          nn.BatchNorm2d(b))
            for a, b in ((4 * c, 2 * c), (2 * c, c))])
        self.redir = nn.ModuleList([v2(2 * c, 2 * c, expansion=2), v2(c, c, expansion=2)])

    def forward(self, x):
        e1 = self.encoder[0](x)
        e2 = self.encoder[1](e1)
        e4 = self.encoder[3](self.encoder[2](e2))
        d2 = F.relu(self.up[0](e4) + self.redir[0](e2))
        return F.relu(self.up[1](d2) + self.redir[1](x))


class CostRefinement(nn.Module):
    """dres0 (two blocks, each + ReLU) then dres1 (block + ReLU + block) with a residual: ``[B, D', h, w]``."""

    def __init__(self, channels: int, *, conv: str = "mobilenet"):
        super().__init__()
        v2 = BLOCKS[conv][0]
        c = channels
        self.dres0 = nn.Sequential(v2(c, c, expansion=3), nn.ReLU(inplace=True),
                                   v2(c, c, expansion=3), nn.ReLU(inplace=True))
        self.dres1 = nn.Sequential(v2(c, c, expansion=3), nn.ReLU(inplace=True), v2(c, c, expansion=3))

    def forward(self, volume):
        cost0 = self.dres0(volume)
        return self.dres1(cost0) + cost0


def make_head(channels: int) -> nn.Sequential:
    """Classifier of one stage: conv3×3 + BN + ReLU, conv3×3 (no bias): ``[B, D', h, w] → [B, D', h, w]``."""
    return nn.Sequential(*conv_bn(channels, channels, 3), nn.ReLU(inplace=True),
                         nn.Conv2d(channels, channels, 3, padding=1, bias=False))


def linear_upsample_matrix(n_in: int, n_out: int) -> torch.Tensor:
    """``[n_out, n_in]`` matrix of 1-D linear interpolation with ``align_corners=False`` (PyTorch's rule)."""
    scale = n_in / n_out
    src = ((torch.arange(n_out, dtype=torch.float64) + 0.5) * scale - 0.5).clamp(min=0.0)
    i0 = src.floor().long().clamp(max=n_in - 1)
    i1 = (i0 + 1).clamp(max=n_in - 1)
    frac = src - i0
    m = torch.zeros(n_out, n_in, dtype=torch.float64)
    m[torch.arange(n_out), i0] += 1.0 - frac
    m[torch.arange(n_out), i1] += frac
    return m.float()


def upsample_cost(cost: torch.Tensor, matrix: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
    """Trilinear upsampling of ``[B, D', h, w]`` to ``[B, max_disp, H, W]``, done separably.

    Bilinear in space on the ``D'`` low-resolution planes, then linear along disparity (``matrix``,
    ``[max_disp, D']``) as one matrix product (the two linear maps commute; resizing ``D'`` planes
    instead of ``max_disp`` is 4× less work). Equal to ``F.interpolate(cost[:, None], (max_disp, H, W),
    mode="trilinear")`` up to float rounding, cheaper, and exportable without 5-D resize.
    """
    up = F.interpolate(cost.contiguous(), size=size, mode="bilinear", align_corners=False)
    b, d, h, w = up.shape
    return torch.matmul(matrix.to(up.dtype), up.reshape(b, d, h * w)).reshape(b, -1, h, w)


def soft_argmin(cost: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Disparity ``Σ_d d·softmax(cost)_d`` and the peak probability, both ``[B, H, W]``, from ``[B, D, H, W]``.

    In float32 whatever the input dtype. With ``e = exp(cost − max_d cost)`` the disparity is
    ``Σ_d d·e_d / Σ_d e_d`` and the peak probability ``1 / Σ_d e_d`` (the peak of ``e`` is 1), so the
    normalised probabilities are never stored (two passes over the volume instead of five).
    """
    e = (cost - cost.amax(dim=1, keepdim=True).float()).exp_()  # float32 from the first pass
    total = e.sum(dim=1)
    b, n, h, w = e.shape
    d = torch.arange(n, dtype=e.dtype, device=e.device).reshape(1, 1, n)
    weighted = torch.matmul(d, e.reshape(b, n, h * w)).reshape(b, h, w)  # Σ_d d·e_d, no copy of e
    return weighted / total, total.reciprocal()


class Heads(nn.Module):
    """The four stage classifiers (on cost0, hg1, hg2, hg3) and their soft-argmin regression."""

    num_stages = 4

    def __init__(self, channels: int, max_disp: int):
        super().__init__()
        self.max_disp = max_disp
        self.classifiers = nn.ModuleList([make_head(channels) for _ in range(self.num_stages)])
        self.register_buffer("upsample", linear_upsample_matrix(channels, max_disp), persistent=False)
        #: CPU inference through the fused head (False: the two-step reference head, e.g. for benchmarks)
        self.fused_inference = True

    def _fused(self, scores: torch.Tensor) -> bool:
        """True when the fused upsampling + soft-argmin applies: CPU inference, no tracer, D = 4·D'."""
        return (self.fused_inference and scores.device.type == "cpu" and not torch.is_grad_enabled()
                and not torch.jit.is_tracing() and self.max_disp == 4 * scores.shape[1])

    def coarse_stage(self, index: int, cost: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
        """Disparity ``[B, H, W]`` of stage ``index`` regressed at 1/4 resolution, upsampled bilinearly.

        Soft-argmin over the ``D'`` planes of the classifier's scores, mapped to full-resolution pixels
        as :meth:`stage`'s trilinear upsampling maps them (plane j ↔ ``s·j + (s − 1)/2`` px, s = max_disp / D'), then resized:
        a training-time stand-in for the intermediate stages (the loss without three full volumes).
        """
        scores = self.classifiers[index](cost)
        with torch.autocast(cost.device.type, enabled=False):
            scale = self.max_disp / scores.shape[1]
            coarse = soft_argmin(scores.float())[0] * scale + (scale - 1) / 2
            return F.interpolate(coarse[:, None], size=size, mode="bilinear", align_corners=False)[:, 0]

    def stage(self, index: int, cost: torch.Tensor, size: tuple[int, int],
              prior: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """Disparity and peak probability ``[B, H, W]`` of stage ``index`` from its cost ``[B, D', h, w]``.

        ``prior``: a log-prior ``[B, max_disp, H, W]`` added to the logits (output-stage guidance), or None.
        CPU inference takes the fused head (:mod:`._fused_regression`: the same outputs to ~1e-4 px without
        the full-resolution volume); with a prior, pixels whose prior is 0 keep the fused output, so
        they equal the unguided network's bit for bit. Training, export and GPUs run the two steps.
        """
        scores = self.classifiers[index](cost)
        fused = self._fused(scores)
        with torch.autocast(cost.device.type, enabled=False):  # the full-resolution volume in float32
            if fused:
                knots = F.interpolate(scores.float().contiguous(), size=size, mode="bilinear", align_corners=False)
                unguided = fused_soft_argmin_x4(knots)
                if prior is None:
                    return unguided
            logits = upsample_cost(scores.float(), self.upsample, size)
        if prior is None:
            return soft_argmin(logits)
        guided = soft_argmin(logits + prior)
        if not fused:
            return guided
        hinted = (prior != 0).any(dim=1)
        return tuple(torch.where(hinted, g, u) for g, u in zip(guided, unguided))
