"""Cost volumes of ActiveEventNet (DESIGN §6 step 3).

All kinds map left/right features ``[B, 32, h, w]`` (h, w = H/4, W/4) to a cost volume
``[B, D', h, w]`` over ``D' = max_disp / 4`` disparities; ``cost[:, d, :, :d]`` is 0 (no match
exists left of column ``d``).

Kinds (``kind=``):

``"dynamic"`` (the paper's)
    Per disparity, a channel gate ``G = σ(conv1×1(GAP(concat(L_d, R_d))))`` (one value per channel,
    sample and disparity) weighs the interleaved channels ``(L_d·G, R_d·(1−G))``; a 1-channel Conv3d
    stack reduces the 64 interleaved channels (depth 64→8→2→1) to one cost.
``"attention"``
    Same, but the gate is computed per pixel (no pooling): adapts locally, costs one 1×1 conv per
    disparity at full ``h×w``.
``"concat"``
    MobileStereoNet-2D: the ungated interleave ``(L_d, R_d)`` through the same Conv3d stack.
``"correlation"``
    ``mean_c(L_d·R_d)``: no learned weights, cheapest, least expressive.

Two implementations compute the same thing. ``reference_loop=True`` is the reference code's loop
over ``d`` on the cropped tensors ``L[..., d:]``, ``R[..., :w−d]`` with real ``Conv3d`` layers. The
batched form folds the disparities into the batch axis (right features shifted and zero-filled,
columns left of ``d`` masked after every spatial layer, so the zero padding of the crops is
reproduced) and runs the 1-channel Conv3d stack as 2-D convolutions (the depth axis, strided by its
kernel, becomes groups of input channels). In eval mode both give the same output up to float
rounding. In training mode the batched BatchNorm statistics pool over all disparities (and the
masked columns) while the loop normalises each disparity on its own: both train, they are not
bit-identical there.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from ._features import FEATURE_CHANNELS

COST_VOLUMES = ("dynamic", "attention", "concat", "correlation")
# Conv3d stack over the interleaved 64 channels: (out channels, depth kernel = depth stride)
_STACK = ((16, 8), (32, 4), (16, 2))


def interleave(left: torch.Tensor, right: torch.Tensor) -> torch.Tensor:
    """``[B, C, h, w]`` ×2 → ``[B, 2C, h, w]`` with channels ``L0, R0, L1, R1, …``."""
    b, c, h, w = left.shape
    return torch.stack((left, right), dim=2).reshape(b, 2 * c, h, w)


def _batch_norm(x: torch.Tensor, bn: nn.modules.batchnorm._BatchNorm) -> torch.Tensor:
    """Apply ``bn`` (a BatchNorm3d over channels) to a 4-D tensor whose channel axis is the same."""
    if bn.training and bn.track_running_stats:
        bn.num_batches_tracked.add_(1)
    use_batch_stats = bn.training or not bn.track_running_stats
    return F.batch_norm(x, bn.running_mean, bn.running_var, bn.weight, bn.bias, use_batch_stats, bn.momentum, bn.eps)


class CostVolume(nn.Module):
    """Cost volume over ``num_disp`` (= D') disparities; see the module docstring for the kinds.

    Parameters
    ----------
    num_disp : int
        D', the number of 1/4-resolution disparities.
    kind : str
        One of :data:`COST_VOLUMES`.
    reference_loop : bool
        Use the per-disparity loop of the reference code instead of the batched form.
    disparity_chunk : int
        Batched form only: disparities processed together (0 = all at once); bounds memory.
    """

    def __init__(self, num_disp: int, *, kind: str = "dynamic", reference_loop: bool = False,
                 disparity_chunk: int = 0):
        super().__init__()
        self.num_disp = num_disp
        self.kind = kind
        self.reference_loop = reference_loop
        self.disparity_chunk = disparity_chunk
        c = FEATURE_CHANNELS
        if kind in ("dynamic", "attention"):
            self.gate = nn.Conv2d(2 * c, c, 1)
        if kind != "correlation":
            layers: list[nn.Module] = []
            in_ch = 1
            for out_ch, k in _STACK:
                layers += [nn.Conv3d(in_ch, out_ch, (k, 3, 3), stride=(k, 1, 1), padding=(0, 1, 1)),
                           nn.BatchNorm3d(out_ch), nn.ReLU()]
                in_ch = out_ch
            self.conv3d = nn.Sequential(*layers)
            self.volume11 = nn.Sequential(nn.Conv2d(in_ch, 1, 1, bias=False), nn.BatchNorm2d(1), nn.ReLU())

    # ------------------------------------------------------------------ shared parts
    def _gated(self, left, right, count):
        """Interleaved (gated) pair ``[N, 64, h, w]``; ``count`` = valid pixels per sample for the pooled gate."""
        if self.kind == "concat":
            return interleave(left, right)
        pair = torch.cat((left, right), dim=1)
        if self.kind == "dynamic":
            pooled = pair.sum(dim=(2, 3), keepdim=True) / count
            g = torch.sigmoid(self.gate(pooled))
        else:
            g = torch.sigmoid(self.gate(pair))
        return interleave(left * g, right * (1 - g))

    # ------------------------------------------------------------------ reference loop
    def _loop(self, left, right):
        b, _, h, w = left.shape
        cost = left.new_zeros((b, self.num_disp, h, w))
        for d in range(self.num_disp):
            l_d, r_d = left[..., d:], right[..., :w - d]
            if self.kind == "correlation":
                cost[:, d, :, d:] = (l_d * r_d).mean(dim=1)
                continue
            x = self._gated(l_d, r_d, float(h * (w - d)))
            x = self.conv3d(x.unsqueeze(1)).squeeze(2)
            cost[:, d, :, d:] = self.volume11(x).squeeze(1)
        return cost

    # ------------------------------------------------------------------ batched form
    def _stack_2d(self, x, mask, b, n_d):
        """The Conv3d stack as 2-D convolutions on ``[N, 64, h, w]`` (N = b·n_d), masked per disparity."""
        h, w = x.shape[-2:]
        convs = [m for m in self.conv3d if isinstance(m, nn.Conv3d)]
        bns = [m for m in self.conv3d if isinstance(m, nn.BatchNorm3d)]
        in_ch = 1
        for conv, bn, (out_ch, k) in zip(convs, bns, _STACK):
            # Conv3d weight [out, in, k, 3, 3] -> 2-D weight over (k, in) channel groups
            weight = conv.weight.permute(0, 2, 1, 3, 4).reshape(out_ch, k * in_ch, 3, 3)
            x = F.conv2d(x.reshape(-1, k * in_ch, h, w), weight, conv.bias, padding=1)
            x = F.relu(_batch_norm(x, bn))
            x = (x.reshape(b, n_d, -1, h, w) * mask).reshape(-1, out_ch, h, w)
            in_ch = out_ch
        return self.volume11(x)

    def _batched_chunk(self, left, right, d0, d1):
        b, c, h, w = left.shape
        n_d = d1 - d0
        ds = torch.arange(d0, d1, device=left.device)
        cols = torch.arange(w, device=left.device)
        mask = (cols[None, :] >= ds[:, None]).to(left.dtype).reshape(1, n_d, 1, 1, w)
        # right features shifted right by d (zero-filled): R_shift[:, d, ..., x] = R[..., x - d]
        padded = torch.cat((right.new_zeros((b, c, h, d1 - 1)), right), dim=-1)  # (F.pad exports a step -1 Slice)
        shifted = torch.stack([padded[..., d1 - 1 - d:d1 - 1 - d + w] for d in range(d0, d1)], dim=1)
        lefts = left.unsqueeze(1) * mask
        lefts, shifted = lefts.reshape(b * n_d, c, h, w), shifted.reshape(b * n_d, c, h, w)
        if self.kind == "correlation":
            return (lefts * shifted).mean(dim=1).reshape(b, n_d, h, w)
        count = (h * (w - ds)).to(left.dtype).repeat(b).reshape(b * n_d, 1, 1, 1)
        x = self._gated(lefts, shifted, count)
        x = self._stack_2d(x, mask, b, n_d)
        return x.reshape(b, n_d, h, w) * mask.reshape(1, n_d, 1, w)

    def _batched(self, left, right):
        step = self.disparity_chunk or self.num_disp
        parts = [self._batched_chunk(left, right, d0, min(d0 + step, self.num_disp))
                 for d0 in range(0, self.num_disp, step)]
        return parts[0] if len(parts) == 1 else torch.cat(parts, dim=1)

    def forward(self, left: torch.Tensor, right: torch.Tensor) -> torch.Tensor:
        """``[B, 32, h, w]`` ×2 → cost volume ``[B, D', h, w]``."""
        return self._loop(left, right) if self.reference_loop else self._batched(left, right)
