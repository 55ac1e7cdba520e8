"""Inference-only fused regression head: 4× linear upsampling along disparity + soft-argmin in one pass.

The heads upsample a ``[B, D', h, w]`` cost trilinearly to ``[B, 4·D', H, W]`` and take the soft-argmin
over disparity. Space and disparity interpolate separably, so after the bilinear resize of the ``D'``
planes (``x``, ``[B, D', H, W]``) each pixel's ``4·D'`` logits are, with ``align_corners=False``:

* ``x_0`` twice (``d = 0, 1``) and ``x_{D'−1}`` twice (``d = 4D' − 2, 4D' − 1``);
* for each segment ``k = 0 … D'−2``: ``x_k + f·Δ_k`` at ``d = 4k + 2 + j``, ``f = 1/8, 3/8, 5/8, 7/8``
  (``j = 0 … 3``), ``Δ_k = x_{k+1} − x_k``.

So a segment's four exponentials form a geometric series: with ``r = exp(−|Δ_k|/4)`` and its largest
term ``e = exp(max(x_k + Δ_k/8, x_k + 7Δ_k/8) − m)`` they sum to ``e·(1 + r + r² + r³)``, and their
disparity moment has a closed form too. Two exponentials per segment instead of four, no
``[B, 4D', H, W]`` volume in memory (the unfused head makes five passes over 73 MB at 352×272 and
192 disparities), all terms ≤ 1 (no overflow), and ``m`` is the exact maximum of the 4·D' logits,
so the peak probability ``1 / Σ e`` is the same quantity as :func:`~._aggregation.soft_argmin`'s.

The exponential is a Cephes-style polynomial with the power of two built from its bits (relative
error ~2e-7, vectorised by LLVM; Numba has no vector ``exp`` without SVML); sums run in float64.
Outputs match the unfused head to ~1e-4 px (tests).
"""

from __future__ import annotations

import numba as nb
import numpy as np
import torch
from numba import types
from numba.extending import intrinsic

_BLOCK = 512  # pixels per work item: 48 planes × 512 float32 stay in L2


@intrinsic
def _int_bits_as_float(typingctx, bits):
    """Reinterpret an int32 as float32 (LLVM bitcast; vectorises)."""
    sig = types.float32(types.int32)

    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], context.get_value_type(types.float32))

    return sig, codegen


@nb.njit(inline="always", fastmath=True)
def _exp_nonpositive(x):
    """``exp(x)`` for float32 ``x <= 0`` (below −87: ~0)."""
    x = max(x, np.float32(-87.0))
    n = np.float32(np.floor(x * np.float32(1.4426950408889634) + np.float32(0.5)))
    r = x - n * np.float32(0.693359375) + n * np.float32(2.12194440e-4)
    p = np.float32(1.9875691500e-4)
    p = p * r + np.float32(1.3981999507e-3)
    p = p * r + np.float32(8.3334519073e-3)
    p = p * r + np.float32(4.1665795894e-2)
    p = p * r + np.float32(1.6666665459e-1)
    p = p * r + np.float32(5.0000001201e-1)
    p = p * r * r + r + np.float32(1.0)
    return p * _int_bits_as_float((np.int32(n) + np.int32(127)) << np.int32(23))


@nb.njit(parallel=True, fastmath=True, cache=True)
def _soft_argmin_x4(x, disparity, peak):
    """``x`` float32 ``[N, P]`` (N knots per pixel) → disparity and peak probability, float32 ``[P]``."""
    n, p_total = x.shape
    last = 4 * n - 1
    eighth, seven_eighths = np.float32(0.125), np.float32(0.875)
    for block in nb.prange((p_total + _BLOCK - 1) // _BLOCK):
        lo = block * _BLOCK
        hi = min(lo + _BLOCK, p_total)
        m = np.empty(hi - lo, np.float32)
        total = np.empty(hi - lo, np.float64)
        moment = np.empty(hi - lo, np.float64)
        for i in range(hi - lo):
            m[i] = max(x[0, lo + i], x[n - 1, lo + i])
        for k in range(n - 1):
            for i in range(hi - lo):
                a, b = x[k, lo + i], x[k + 1, lo + i]
                m[i] = max(m[i], max(a + eighth * (b - a), a + seven_eighths * (b - a)))
        for i in range(hi - lo):
            e0 = _exp_nonpositive(x[0, lo + i] - m[i])
            e1 = _exp_nonpositive(x[n - 1, lo + i] - m[i])
            total[i] = 2.0 * e0 + 2.0 * e1
            moment[i] = 1.0 * e0 + (2 * last - 1) * np.float64(e1)
        for k in range(n - 1):
            first = np.float32(4 * k + 2)
            for i in range(hi - lo):
                a, b = x[k, lo + i], x[k + 1, lo + i]
                delta = b - a
                rising = delta >= 0
                top = a + (seven_eighths * delta if rising else eighth * delta)
                e = _exp_nonpositive(top - m[i])
                r = _exp_nonpositive(np.float32(-0.25) * abs(delta))
                r2 = r * r
                r3 = r2 * r
                s = np.float32(1.0) + r + r2 + r3
                # Σ_j j·term_j / e: the largest term sits at j = 3 when rising, at j = 0 otherwise
                j_sum = (np.float32(3.0) + np.float32(2.0) * r + r2) if rising else (r + np.float32(2.0) * r2
                                                                                     + np.float32(3.0) * r3)
                total[i] += e * s
                moment[i] += e * (first * s + j_sum)
        for i in range(hi - lo):
            disparity[lo + i] = moment[i] / total[i]
            peak[lo + i] = 1.0 / total[i]


def fused_soft_argmin_x4(knots: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Soft-argmin over the 4× linearly upsampled disparity axis of ``knots`` ``[B, D', H, W]``.

    Returns disparity (pixels, ``0 … 4D' − 1``) and peak probability, float32 ``[B, H, W]``: what
    ``soft_argmin(upsample_cost(...))`` gives for the ``[4D', D']`` interpolation matrix, without
    building the ``[B, 4D', H, W]`` volume. CPU tensors, no autograd. Uses Numba with as many threads
    as torch (``torch.get_num_threads()``). Pixels with a non-finite knot get NaN.
    """
    b, n, h, w = knots.shape
    x = knots.detach().float().permute(1, 0, 2, 3).reshape(n, b * h * w).contiguous().numpy()
    disparity = np.empty(b * h * w, np.float32)
    peak = np.empty(b * h * w, np.float32)
    previous = nb.get_num_threads()
    nb.set_num_threads(max(1, min(torch.get_num_threads(), nb.config.NUMBA_NUM_THREADS)))
    try:
        _soft_argmin_x4(x, disparity, peak)
    finally:
        nb.set_num_threads(previous)
    disparity, peak = torch.from_numpy(disparity).reshape(b, h, w), torch.from_numpy(peak).reshape(b, h, w)
    if not bool(torch.isfinite(knots).all()):  # fastmath assumes finite inputs: NaN/inf pixels say so, as unfused
        bad = ~torch.isfinite(knots).all(dim=1)
        disparity[bad] = float("nan")
        peak[bad] = float("nan")
    return disparity, peak
