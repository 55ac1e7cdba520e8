"""The classical-seeded network (DESIGN §6): a classical disparity map refined and completed by a network.

Input: T event bins per view as for ActiveEventNet+ (``[B, T, C, H, W]``, oldest first, the last bin is
the label's), a seed disparity ``[B, H, W]`` (px, NaN = none; e.g. census_pattern's) and its confidence.

1. The seed is hole-filled (2-D nearest, :func:`fill_seed`); ``distance`` is each pixel's distance to
   its nearest seed (px).
2. Dense convolutional features ``[B·T, 32, H/4, W/4]`` per bin and view (:class:`DenseFeatures`).
3. A full-range correlation volume of the reference bin (``max_disp / 4`` planes at 1/4 resolution)
   gives a coarse estimate by soft-argmin; it centres the search where no seed is within ``near_px``.
4. A narrow band of ``2·band_px + 1`` disparities at 1 px spacing around the centre (the filled seed,
   or the coarse estimate far from seeds): the right features are sampled at ``x − d/4`` (bilinear)
   and compared with group-wise correlation, per bin; a recurrent cell (:mod:`._temporal`) fuses the
   T bands.
5. A U-Net (:class:`_SeedUNet`) adds a full-resolution residual and gives a confidence logit: its
   encoder reads the reference bin's event image and the seed's maps at full resolution; the fused
   band, the band's own answer (its soft-argmin around the centre) and the reference features join at
   1/4 through a zero-initialised 1×1 convolution; its decoder returns to full resolution with skips.
   The residual layer starts at 0, so an **untrained network returns the filled seed** (where an image
   has no seed at all, the coarse estimate). Gradients are kept apart: the refinement reads the
   matching context detached from the features (which learn from the coarse and band losses only), and
   the confidence head reads the U-Net's last features detached.

Why (``benchmarks/seeded_probe.py``: simulated seeds, 96×192 crops of ``sim_v3`` + 30 % curriculum, batch 4,
AdamW 1e-3, 1 AMD EPYC thread; mean EPE over steps 126–150, the filled seed 2.012 px): a refinement at 1/4
resolution with a small full-resolution edge head and a learned gain on the band's answer, 2.005 (it
did not learn); this U-Net with all gradients shared, 1.971; with the context detached, 1.961; with
the confidence loss also kept off the trunk, 1.897; trained on the disparity loss alone, 1.881; a plain
full-resolution U-Net on the seed maps alone, 1.805.

Output: dense disparity ``[B, H, W]`` (px) and confidence ``[B, H, W]`` in (0, 1).
"""

from __future__ import annotations

import math

import numpy as np
import torch
import torch.nn.functional as F
from scipy import ndimage
from torch import nn

from .._errors import ShapeError
from ._aggregation import soft_argmin
from ._blocks import MBV2, conv_bn
from ._cost_volume import CostVolume
from ._errors import ModelSettingsError
from ._inference import cat_channels
from ._models import _settings
from ._narrow import narrow_refinement, refinement_width
from ._settings import ActiveEventNetPlusSeededSettings
from ._temporal import TemporalFusion

#: Seed distances are clipped here before they enter the network (px).
_FAR_PX = 32.0


def fill_seed(seed: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Nearest-filled seed and distance to the nearest seed, both ``[B, H, W]`` float32 (px).

    A sample with no finite seed gives NaN fill and +inf distance. Computed on the CPU (SciPy's
    exact Euclidean distance transform) and returned on ``seed``'s device; not differentiable.
    """
    values = seed.detach().float().cpu().numpy()
    filled, distance = np.empty_like(values), np.empty_like(values)
    for i, s in enumerate(values):
        holes = ~np.isfinite(s)
        if holes.all():
            filled[i], distance[i] = np.nan, np.inf
            continue
        dist, (rows, cols) = ndimage.distance_transform_edt(holes, return_indices=True)
        filled[i], distance[i] = s[rows, cols], dist
    return torch.from_numpy(filled).to(seed.device), torch.from_numpy(distance).to(seed.device)


class DenseFeatures(nn.Module):
    """``[N, C_in, H, W]`` → ``[N, 32, H/4, W/4]``: five dense 3×3 convolutions (BN + ReLU between).

    Dense rather than depthwise-separable on purpose: on curriculum scenes, with a cosine correlation
    and soft-argmin on top (64×128, max_disp 48, 150 steps from random init), these features reached
    5.64 px where a MobileNet stack of the same depth (MBV2/MBV1 blocks) reached 8.9 px (floor 7.97).
    About 0.7 GMAC per view and bin at 352×272.
    """

    def __init__(self, in_channels: int = 3, channels: int = 32):
        super().__init__()
        self.net = nn.Sequential(
            *conv_bn(in_channels, 32, 3, stride=2), nn.ReLU(inplace=True),
            *conv_bn(32, 32, 3), nn.ReLU(inplace=True),
            *conv_bn(32, 64, 3, stride=2), nn.ReLU(inplace=True),
            *conv_bn(64, 64, 3), nn.ReLU(inplace=True),
            nn.Conv2d(64, channels, 3, padding=1))
        self.channels_last_input = False  # set by learned.to_channels_last (inference)

    def forward(self, x):
        if self.channels_last_input:
            x = x.contiguous(memory_format=torch.channels_last)
        return self.net(x)


def band_correlation(left: torch.Tensor, right: torch.Tensor, centre: torch.Tensor, offsets: torch.Tensor,
                     groups: int) -> torch.Tensor:
    """Group-wise correlation ``[N, groups·K, h, w]`` of ``left`` with ``right`` sampled at ``x − (centre + o_k)/4``.

    ``left``, ``right``: ``[N, C, h, w]`` 1/4-resolution features; ``centre``: ``[N, 1, h, w]`` disparity
    (full-resolution px); ``offsets``: ``[K]`` px. The right view is interpolated linearly along x
    (rows are exact); samples outside it are 0.

    Correlation is linear in the right features, so each offset's value is the linear interpolation of
    the correlations at its two neighbouring integer columns. The ``K`` offsets of one pixel span
    ``(max o − min o)/4`` columns, so only ``ceil(span) + 2`` whole-column correlations are computed per
    pixel (4 for ±4 px) instead of ``K`` bilinear samples of every channel; equal to grid sampling up to
    float rounding (``tests/learned/test_seeded.py``), about 3× faster.
    """
    n, c, h, w = left.shape
    k = len(offsets)
    o = offsets.to(left.dtype)
    xs = torch.arange(w, dtype=left.dtype, device=left.device).reshape(1, 1, 1, w)
    x_right = xs - (centre + o.reshape(1, -1, 1, 1)) / 4  # [N, K, h, w] sampling columns
    cols = math.ceil(float(o.max() - o.min()) / 4) + 2
    base = torch.floor(xs - (centre + o.max()) / 4)  # [N, 1, h, w]: the leftmost column any offset reads
    lg = left.reshape(n, groups, c // groups, h, w)
    whole = []
    for j in range(cols):  # correlation with the right view at column base + j, 0 outside it
        column = base + j
        index = column.clamp(0, w - 1).long().expand(n, c, h, w)
        r = torch.gather(right, 3, index).reshape(n, groups, c // groups, h, w)
        inside = ((column >= 0) & (column <= w - 1)).to(left.dtype)
        whole.append((lg * r).mean(dim=2) * inside)
    whole = torch.stack(whole, dim=2)  # [N, groups, cols, h, w]
    i0 = (torch.floor(x_right) - base).clamp(0, cols - 2)  # [N, K, h, w]: the left neighbour's column
    weight = (x_right - base - i0).unsqueeze(1)  # of the right neighbour
    i0 = i0.long().unsqueeze(1).expand(n, groups, k, h, w)
    c0, c1 = torch.gather(whole, 2, i0), torch.gather(whole, 2, i0 + 1)
    return (c0 + weight * (c1 - c0)).reshape(n, groups * k, h, w)


class _SeedUNet(nn.Module):
    """Residual (px) and confidence logit ``[N, H, W]`` from full-resolution seed maps and 1/4-resolution context.

    A U-Net over the reference bin's event image and the seed's maps (filled disparity, validity,
    confidence, distance): two 3×3 convolutions per level at 1, 1/2 and 1/4 resolution, a decoder with
    skips back to full resolution, so corrections follow the event image's edges. The matching context
    (fused band, its answer, the reference features, pooled maps) joins at 1/4 through a 1×1
    convolution that starts at 0, like the residual layer: the untrained network returns the filled seed,
    and early training is that of the plain U-Net, which learns from the seed maps alone, before the
    matching features are useful.
    """

    def __init__(self, image_channels: int, context_channels: int, width: int = 32):
        super().__init__()
        seed_maps = 4  # filled / max_disp, validity, confidence, distance / _FAR_PX
        block = lambda i, o, stride=1: [*conv_bn(i, o, 3, stride=stride), nn.ReLU(inplace=True)]  # noqa: E731
        self.enc1 = nn.Sequential(*block(image_channels + seed_maps, width), *block(width, width))
        self.enc2 = nn.Sequential(*block(width, 2 * width, 2), *block(2 * width, 2 * width))
        self.enc4 = nn.Sequential(*block(2 * width, 2 * width, 2), *block(2 * width, 2 * width))
        self.context = nn.Conv2d(context_channels, 2 * width, 1)
        self.mid = nn.Sequential(*block(2 * width, 2 * width))
        self.dec2 = nn.Sequential(*block(4 * width, 2 * width))
        self.dec1 = nn.Sequential(*block(3 * width, width))
        self.residual = nn.Conv2d(width, 1, 3, padding=1)
        self.confidence = nn.Conv2d(width, 1, 3, padding=1)
        for layer in (self.context, self.residual):
            nn.init.zeros_(layer.weight)
            nn.init.zeros_(layer.bias)
        self.heads = None  # inference: both heads in one convolution (fuse_for_inference)

    @torch.no_grad()
    def fuse_for_inference(self) -> None:
        """Inference only: the residual and confidence heads as one 2-output convolution over the same features.

        Same answers (the two filters side by side); one pass over the full-resolution features instead of two,
        5 ms instead of 10 at 352×272 on 2 AMD EPYC Zen 3 threads. Training keeps them apart (the confidence
        reads the features detached), so this raises in training mode.
        """
        if self.training:
            raise ModelSettingsError("fuse_for_inference: the model is in training mode; call model.eval() first")
        heads = nn.Conv2d(self.residual.in_channels, 2, 3, padding=1).to(self.residual.weight)
        heads.weight.copy_(torch.cat((self.residual.weight, self.confidence.weight)))
        heads.bias.copy_(torch.cat((self.residual.bias, self.confidence.bias)))
        self.heads = heads.eval()

    def forward(self, full, context):
        """``full``: ``[N, C_img + 4, H, W]``; ``context``: ``[N, C_ctx, H/4, W/4]``."""
        e1 = self.enc1(full)
        e2 = self.enc2(e1)
        x4 = self.mid(self.enc4(e2) + self.context(context))
        up = lambda x, ref: F.interpolate(x, size=ref.shape[-2:], mode="bilinear", align_corners=False)  # noqa: E731
        d2 = self.dec2(cat_channels((up(x4, e2), e2)))
        d1 = self.dec1(cat_channels((up(d2, e1), e1)))
        if self.heads is not None:
            both = self.heads(d1)
            return both[:, 0], both[:, 1]
        # the confidence head reads the trunk detached: its loss must not pull on the residual's features
        return self.residual(d1)[:, 0], self.confidence(d1.detach())[:, 0]


class ActiveEventNetPlusSeeded(nn.Module):
    """The classical-seeded network (see the module docstring).

    Parameters
    ----------
    settings : ActiveEventNetPlusSeededSettings, optional
    **kwargs
        Fields of :class:`ActiveEventNetPlusSeededSettings` (override those of ``settings``).
    """

    def __init__(self, settings: ActiveEventNetPlusSeededSettings | None = None, **kwargs):
        super().__init__()
        s = self.settings = _settings(ActiveEventNetPlusSeededSettings, settings, kwargs)
        self.features = DenseFeatures(s.in_channels, s.feature_channels)
        self.coarse = CostVolume(s.num_disp, kind="correlation")
        self.coarse_scale = nn.Parameter(torch.tensor(10.0))  # correlation → logits
        self.band_scale = nn.Parameter(torch.tensor(10.0))
        self.register_buffer("offsets", torch.arange(-s.band_px, s.band_px + 1, dtype=torch.float32), persistent=False)
        band_channels = s.groups * len(self.offsets)
        self.temporal = TemporalFusion(band_channels, s.hidden, cell=s.temporal_cell)
        aux = 6  # band offset, centre − fill, seed validity, confidence, distance, fill (all pooled)
        self.refine = _SeedUNet(s.in_channels, band_channels + s.feature_channels + aux, width=s.refine_width)

    def adapt_weights(self, tensors: dict) -> dict:
        """``tensors`` of a seeded network with a refinement at least as wide as this one's, narrowed to it
        (:func:`narrow_refinement`); other tensors pass unchanged (``transfer_weights`` calls this)."""
        if "refine.enc1.0.weight" in tensors and refinement_width(tensors) > self.settings.refine_width:
            return narrow_refinement(tensors, self.settings.refine_width)
        return tensors

    def _check(self, left, right, seed, seed_confidence):
        for name, x in (("left", left), ("right", right)):
            if not isinstance(x, torch.Tensor) or x.ndim != 5 or x.shape[2] != self.settings.in_channels:
                raise ShapeError(f"{name}: expected a tensor [B, T, {self.settings.in_channels}, H, W], found "
                                 f"{tuple(x.shape) if isinstance(x, torch.Tensor) else type(x).__name__}")
        if left.shape != right.shape:
            raise ShapeError(f"left and right must have the same shape, found {tuple(left.shape)} and {tuple(right.shape)}")
        b, _, _, height, width = left.shape
        if height % 16 or width % 16:
            raise ShapeError(f"left: H and W must be multiples of 16 (pad the input), found {height}x{width}")
        if width // 4 < self.settings.num_disp:
            raise ShapeError(f"left: W/4 = {width // 4} must be >= max_disp/4 = {self.settings.num_disp}")
        for name, x in (("seed", seed), ("seed_confidence", seed_confidence)):
            if x is not None and (not isinstance(x, torch.Tensor) or tuple(x.shape) != (b, height, width)):
                raise ShapeError(f"{name}: expected a tensor [B, H, W] = {(b, height, width)}, found "
                                 f"{tuple(x.shape) if isinstance(x, torch.Tensor) else type(x).__name__}")

    def forward(self, left: torch.Tensor, right: torch.Tensor, seed: torch.Tensor, seed_confidence=None, *,
                stages: str = "last"):
        """Dense disparity and confidence ``[B, H, W]`` each (``stages="train"``: also the two intermediate answers).

        Parameters
        ----------
        left, right : Tensor, shape (B, T, C, H, W)
            Event bins, oldest first (the last is the label's); H, W multiples of 16.
        seed : Tensor, shape (B, H, W)
            Classical disparity (px), NaN where there is none.
        seed_confidence : Tensor, shape (B, H, W), optional
            Its confidence in [0, 1] (None: 1 where there is a seed).
        stages : {"last", "train"}
            ``"train"`` adds, for their auxiliary losses, the coarse full-range estimate and the band's own
            answer (its soft-argmin around the centre), both ``[B, H, W]`` px.
        """
        if stages not in ("last", "train"):
            raise ModelSettingsError(f"stages must be 'last' or 'train', got {stages!r}")
        self._check(left, right, seed, seed_confidence)
        b, t = left.shape[:2]
        # one features pass over every bin of both views (in training, BatchNorm pools them all)
        feats = self.features(torch.cat((left.flatten(0, 1), right.flatten(0, 1))))
        fl, fr = feats.unflatten(0, (2 * b, t)).chunk(2)  # [B, T, 32, h, w] each
        return self.decode(fl, fr, left[:, -1], seed, seed_confidence, stages=stages)

    def encode_bin(self, left: torch.Tensor, right: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Features ``[B, 32, H/4, W/4]`` of one bin pair ``[B, C, H, W]`` each (what streaming caches per bin)."""
        feats = self.features(torch.cat((left, right)))
        return feats.chunk(2)

    def decode(self, fl: torch.Tensor, fr: torch.Tensor, reference: torch.Tensor, seed: torch.Tensor,
               seed_confidence=None, *, stages: str = "last", fill=None):
        """Everything after the features: disparity and confidence ``[B, H, W]`` (see :meth:`forward`).

        ``fl``, ``fr``: per-bin features ``[B, T, 32, h, w]``, oldest first (:meth:`encode_bin`); ``reference``:
        the newest bin's left input ``[B, C, H, W]``; ``seed``, ``seed_confidence``: ``[B, H, W]``;
        ``fill``: ``fill_seed(seed)`` when the caller has it (the ONNX graph takes it as inputs), else computed.
        """
        s = self.settings
        # the correlations below are element-wise over channel groups: 3× faster on contiguous NCHW than on
        # the channels-last features of inference (prepare_for_inference)
        fl, fr = fl.contiguous(), fr.contiguous()
        b, t = fl.shape[:2]
        height, width = reference.shape[-2:]
        valid = torch.isfinite(seed)
        conf = (valid.float() if seed_confidence is None else
                torch.where(valid, torch.nan_to_num(seed_confidence.float(), nan=0.0).clamp(0, 1), 0.0))
        filled, distance = fill_seed(seed) if fill is None else fill
        h, w = fl.shape[-2:]
        scale = s.max_disp / s.num_disp
        coarse_q = soft_argmin(self.coarse(fl[:, -1], fr[:, -1]) * self.coarse_scale)[0] * scale + (scale - 1) / 2
        coarse = F.interpolate(coarse_q[:, None], size=(height, width), mode="bilinear", align_corners=False)[:, 0]
        no_seed = ~torch.isfinite(filled)
        filled = torch.where(no_seed, coarse.detach(), filled)  # an image without seeds starts from the coarse answer
        distance = torch.where(no_seed, torch.full_like(distance, _FAR_PX), distance.clamp(max=_FAR_PX))

        pool = lambda x: F.avg_pool2d(x[:, None], 4)  # noqa: E731 — [B, H, W] → [B, 1, h, w]
        fill_q, dist_q = pool(filled), -F.max_pool2d(-distance[:, None], 4)
        centre = torch.where(dist_q <= s.near_px, fill_q, coarse_q[:, None].detach())
        bands = band_correlation(fl.flatten(0, 1), fr.flatten(0, 1), centre.repeat_interleave(t, 0), self.offsets,
                                 s.groups)
        # the refinement reads the matching context detached: the features learn from their own losses
        # (coarse, band) and the refinement (temporal cell included) learns to read them (module docstring)
        fused = self.temporal(bands.detach().unflatten(0, (b, t)))
        k = len(self.offsets)
        band_mean = bands.unflatten(0, (b, t))[:, -1].reshape(b, s.groups, k, h, w).mean(1)
        probs = torch.softmax(band_mean * self.band_scale, dim=1)
        band_offset = (probs * self.offsets.reshape(1, -1, 1, 1)).sum(1, keepdim=True)  # px
        aux = torch.cat((band_offset / s.band_px, (centre - fill_q) / s.band_px, pool(valid.float()), pool(conf),
                         dist_q / _FAR_PX, fill_q / s.max_disp), dim=1)
        full = torch.cat((reference, (filled / s.max_disp)[:, None], valid.float()[:, None], conf[:, None],
                          (distance / _FAR_PX)[:, None]), dim=1)
        residual, logit = self.refine(full, torch.cat((fused, fl[:, -1].detach(), aux.detach()), dim=1))
        up = lambda x: F.interpolate(x[:, None], size=(height, width), mode="bilinear", align_corners=False)[:, 0]  # noqa: E731
        disparity = filled + residual
        confidence = torch.sigmoid(logit)
        if stages == "last":
            return disparity, confidence
        return disparity, confidence, coarse, up((centre + band_offset)[:, 0])
