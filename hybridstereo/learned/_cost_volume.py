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
reproduced) and runs the 1-channel Conv3d stack as grouped 2-D convolutions (the depth axis,
strided by its kernel, becomes channel groups; eval-mode BatchNorm folded into the weights). In eval mode both give the same output up to float
rounding. In training mode the batched BatchNorm statistics pool over all disparities (and the
masked columns) while the loop normalises each disparity on its own: both train, they are not
bit-identical there.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from ._features import FEATURE_CHANNELS
from ._inference import conv2d_activation

COST_VOLUMES = ("dynamic", "attention", "concat", "correlation")
# Conv3d stack over the interleaved 64 channels: (out channels, depth kernel = depth stride)
_STACK = ((16, 8), (32, 4), (16, 2))


def interleave(left: torch.Tensor, right: torch.Tensor) -> torch.Tensor:
    """``[B, C, h, w]`` ×2 → ``[B, 2C, h, w]`` with channels ``L0, R0, L1, R1, …``."""
    b, c, h, w = left.shape
    return torch.stack((left, right), dim=2).reshape(b, 2 * c, h, w)


def _functional() -> bool:
    """True when ops must stay out-of-place: autograd is recording or a tracer (ONNX export) is watching."""
    return torch.is_grad_enabled() or torch.jit.is_tracing()


def _batch_norm(x: torch.Tensor, bn: nn.modules.batchnorm._BatchNorm) -> torch.Tensor:
    """Apply ``bn`` (a BatchNorm3d over channels) to a 4-D tensor whose channel axis is the same."""
    momentum = 0.0 if bn.momentum is None else bn.momentum
    if bn.training and bn.track_running_stats:
        bn.num_batches_tracked.add_(1)
        if bn.momentum is None:  # cumulative average, as nn.BatchNorm does
            momentum = 1.0 / float(bn.num_batches_tracked)
    use_batch_stats = bn.training or not bn.track_running_stats
    return F.batch_norm(x, bn.running_mean, bn.running_var, bn.weight, bn.bias, use_batch_stats, momentum, bn.eps)


def _zero_left_columns(x: torch.Tensor, starts) -> None:
    """In place: ``x[n, :, :, :starts[n]] = 0`` for ``x`` ``[N, C, h, w]`` (the masked columns only)."""
    for n, start in enumerate(starts):
        if start:
            x[n, :, :, :start].zero_()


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
            g = torch.sigmoid(self.gate(pair.sum(dim=(2, 3), keepdim=True) / count))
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
    def _stack_2d(self, x, mask, starts):
        """The Conv3d stack as grouped 2-D convolutions on ``[N, 64, h, w]``; ``mask`` ``[N, 1, 1, w]``
        (0 left of each sample's disparity, 1 elsewhere); ``starts``: those disparities, one int per sample.

        Depth position j of a layer with depth kernel k reads input positions ``k·j … k·j + k − 1``;
        with the depth positions laid out as channel groups, that is a 2-D convolution with one group
        per output position and the Conv3d weight (shared by the groups). No reshapes between layers,
        so a channels-last input stays channels-last. In eval mode BatchNorm is folded into the weights.
        """
        n, _, h, w = x.shape
        convs = [m for m in self.conv3d if isinstance(m, nn.Conv3d)]
        bns = [m for m in self.conv3d if isinstance(m, nn.BatchNorm3d)]
        depth, in_ch = 2 * FEATURE_CHANNELS, 1
        for conv, bn, (out_ch, k) in zip(convs, bns, _STACK):
            depth //= k
            weight = conv.weight.permute(0, 2, 1, 3, 4).reshape(out_ch, k * in_ch, 3, 3)
            bias = conv.bias
            fold = not (bn.training or not bn.track_running_stats)
            if fold:
                scale = bn.weight / torch.sqrt(bn.running_var + bn.eps)
                weight = weight * scale[:, None, None, None]
                bias = (bias - bn.running_mean) * scale + bn.bias
            weight, bias = weight.repeat(depth, 1, 1, 1), bias.repeat(depth)
            if fold and not _functional():  # inference: convolution and ReLU as one call
                x = conv2d_activation(x, weight, bias, padding=(1, 1), groups=depth, post_op="relu")
                _zero_left_columns(x, starts)
            else:
                x = F.conv2d(x, weight, bias, padding=1, groups=depth)
                if not fold:
                    x = _batch_norm(x.reshape(n * depth, out_ch, h, w), bn).reshape(n, depth * out_ch, h, w)
                x = F.relu(x) * mask.to(x.dtype) if _functional() else x.relu_().mul_(mask.to(x.dtype))
            in_ch = out_ch
        return self.volume11(x)

    def _pooled_gate(self, left, right, ds):
        """Dynamic gate ``[b, n_d, c, 1, 1]`` from column prefix sums (no batched copy is pooled)."""
        b, c, h, w = left.shape
        zeros = left.new_zeros((b, c, 1), dtype=torch.float32)
        pre_l = torch.cat((zeros, left.float().sum(2).cumsum(-1)), dim=-1)  # pre[k] = Σ_{x<k}
        pre_r = torch.cat((zeros, right.float().sum(2).cumsum(-1)), dim=-1)
        sum_l = pre_l[..., w:w + 1] - pre_l[..., ds]  # Σ_{x ≥ d} L
        sum_r = pre_r[..., w - ds]  # Σ_{x < w − d} R
        pooled = torch.cat((sum_l, sum_r), dim=1) / (h * (w - ds)).float()  # [b, 2c, n_d]
        pooled = pooled.permute(0, 2, 1).reshape(-1, 2 * c, 1, 1).to(left.dtype)
        return torch.sigmoid(self.gate(pooled)).reshape(b, -1, c, 1, 1)

    def _pair_volume(self, left, right, padded, ds, mask, d0, d1):
        """Interleaved, gated pairs ``[b·n_d, 64, h, w]`` (channels-last when ``left`` is)."""
        b, c, h, w = left.shape
        n_d = d1 - d0
        views = [padded[..., d1 - 1 - d:d1 - 1 - d + w] for d in range(d0, d1)]
        if self.kind == "attention":
            lefts = (left.unsqueeze(1) * mask).reshape(b * n_d, c, h, w)
            shifted = torch.stack(views, dim=1).reshape(b * n_d, c, h, w)
            return self._gated(lefts, shifted, None)
        g = self._pooled_gate(left, right, ds) if self.kind == "dynamic" else None
        left_weight = mask if g is None else g.to(left.dtype) * mask  # [b?, n_d, c?, 1, w]
        if _functional():
            right_part = torch.stack(views, dim=1)
            if g is not None:
                right_part = right_part * (1 - g).to(left.dtype)
            x = torch.stack((left.unsqueeze(1) * left_weight, right_part), dim=3)
            return x.reshape(b * n_d, 2 * c, h, w)
        # inference: write both halves straight into one buffer (no intermediate copies)
        channels_last = left.is_contiguous(memory_format=torch.channels_last) and not left.is_contiguous()
        if channels_last:
            buf = left.new_empty((b, n_d, h, w, c, 2))
            x = buf.permute(0, 1, 4, 5, 2, 3)
        else:
            x = left.new_empty((b, n_d, c, 2, h, w))
        torch.mul(left.unsqueeze(1), left_weight, out=x[:, :, :, 0])
        for k, view in enumerate(views):
            if g is None:
                x[:, k, :, 1].copy_(view)
            else:
                torch.mul(view, (1 - g[:, k]).to(left.dtype), out=x[:, k, :, 1])
        if channels_last:
            return buf.view(b * n_d, h, w, 2 * c).permute(0, 3, 1, 2)
        return x.view(b * n_d, 2 * c, h, w)

    def _batched_chunk(self, left, right, d0, d1):
        b, c, h, w = left.shape
        n_d = d1 - d0
        ds = torch.arange(d0, d1, device=left.device)
        cols = torch.arange(w, device=left.device)
        mask = (cols[None, :] >= ds[:, None]).to(left.dtype).reshape(1, n_d, 1, 1, w)
        # right features shifted right by d (zero-filled): R_shift[:, d, ..., x] = R[..., x - d]
        padded = torch.cat((right.new_zeros((b, c, h, d1 - 1)), right), dim=-1)  # (F.pad exports a step -1 Slice)
        if self.kind == "correlation":
            shifted = torch.stack([padded[..., d1 - 1 - d:d1 - 1 - d + w] for d in range(d0, d1)], dim=1)
            return (left.unsqueeze(1) * shifted).mean(dim=2) * mask[:, :, 0]  # 0/1 mask after the mean: a pass less
        x = self._pair_volume(left, right, padded, ds, mask, d0, d1)
        mask = mask.reshape(1, n_d, 1, 1, w).expand(b, n_d, 1, 1, w).reshape(b * n_d, 1, 1, w)
        out = self._stack_2d(x, mask, [d for _ in range(b) for d in range(d0, d1)])
        return out.reshape(b, n_d, h, w) * mask.reshape(b, n_d, 1, w).to(out.dtype)

    def _batched(self, left, right):
        step = self.disparity_chunk or self.num_disp
        parts = [self._batched_chunk(left, right, d0, min(d0 + step, self.num_disp))
                 for d0 in range(0, self.num_disp, step)]
        return parts[0] if len(parts) == 1 else torch.cat(parts, dim=1)

    def forward(self, left: torch.Tensor, right: torch.Tensor) -> torch.Tensor:
        """``[B, 32, h, w]`` ×2 → cost volume ``[B, D', h, w]``."""
        return self._loop(left, right) if self.reference_loop else self._batched(left, right)
