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
5. The band's own answer (its soft-argmin, relative to the filled seed) enters the residual through a
   learned gain, and a small encoder–decoder at 1/4 resolution, reading the fused band, that answer,
   the reference bin's features and the seed's maps, adds a residual and gives a confidence logit; a
   full-resolution head adds an edge-aware residual. The gain and both residual layers start at 0, so
   an **untrained network returns the filled seed** (where an image has no seed at all, the coarse
   estimate). The gain is the short path that lets training start from matching (measured on one
   fixed batch: without it 200 steps take the error from 1.91 to 1.50 px).

Output: dense disparity ``[B, H, W]`` (px) and confidence ``[B, H, W]`` in (0, 1).
"""

from __future__ import annotations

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
from ._models import _settings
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

    def forward(self, x):
        return self.net(x)


def band_correlation(left: torch.Tensor, right: torch.Tensor, centre: torch.Tensor, offsets: torch.Tensor,
                     groups: int) -> torch.Tensor:
    """Group-wise correlation ``[N, groups·K, h, w]`` of ``left`` with ``right`` sampled at ``x − (centre + o_k)/4``.

    ``left``, ``right``: ``[N, C, h, w]`` 1/4-resolution features; ``centre``: ``[N, 1, h, w]`` disparity
    (full-resolution px); ``offsets``: ``[K]`` px. Samples outside the right view are 0.
    """
    n, c, h, w = left.shape
    xs = torch.arange(w, dtype=left.dtype, device=left.device).reshape(1, 1, 1, w)
    ys = torch.arange(h, dtype=left.dtype, device=left.device).reshape(1, 1, h, 1).expand(n, len(offsets), h, w)
    x_right = xs - (centre + offsets.reshape(1, -1, 1, 1).to(left.dtype)) / 4  # [N, K, h, w]
    grid = torch.stack((2 * x_right / max(w - 1, 1) - 1, 2 * ys / max(h - 1, 1) - 1), dim=-1)  # [N, K, h, w, 2]
    k = len(offsets)
    sampled = F.grid_sample(right, grid.reshape(n, k * h, w, 2), mode="bilinear", padding_mode="zeros",
                            align_corners=True).reshape(n, c, k, h, w)
    lg = left.reshape(n, groups, c // groups, 1, h, w)
    rg = sampled.reshape(n, groups, c // groups, k, h, w)
    return (lg * rg).mean(dim=2).reshape(n, groups * k, h, w)


class _Refinement(nn.Module):
    """Encoder–decoder at 1/4 resolution: ``[N, C_in, h, w]`` → residual (px) and confidence logit, ``[N, h, w]`` each."""

    def __init__(self, in_channels: int, width: int = 48):
        super().__init__()
        self.stem = nn.Sequential(*conv_bn(in_channels, width, 1), nn.ReLU(inplace=True), MBV2(width, width, expansion=2))
        self.down = nn.Sequential(MBV2(width, 2 * width, stride=2, expansion=2), MBV2(2 * width, 2 * width, expansion=2))
        self.up = nn.Sequential(nn.ConvTranspose2d(2 * width, width, 3, stride=2, padding=1, output_padding=1,
                                                   bias=False), nn.BatchNorm2d(width))
        self.fuse = MBV2(width, width, expansion=2)
        self.residual = nn.Conv2d(width, 1, 3, padding=1)
        self.confidence = nn.Conv2d(width, 1, 3, padding=1)
        nn.init.zeros_(self.residual.weight)
        nn.init.zeros_(self.residual.bias)

    def forward(self, x):
        x0 = self.stem(x)
        x = self.fuse(F.relu(self.up(self.down(x0)) + x0))
        return self.residual(x)[:, 0], self.confidence(x)[:, 0]


class _EdgeHead(nn.Module):
    """Full-resolution residual from the upsampled disparity and the reference bin's event image."""

    def __init__(self, in_channels: int, width: int = 16):
        super().__init__()
        self.net = nn.Sequential(nn.Conv2d(in_channels + 4, width, 3, padding=1), nn.ReLU(inplace=True),
                                 nn.Conv2d(width, width, 3, padding=1), nn.ReLU(inplace=True),
                                 nn.Conv2d(width, 1, 3, padding=1))
        nn.init.zeros_(self.net[-1].weight)
        nn.init.zeros_(self.net[-1].bias)

    def forward(self, image, disparity, validity, confidence, max_disp: int):
        x = torch.cat((image, (disparity / max_disp)[:, None], validity[:, None], confidence[:, None],
                       torch.ones_like(validity)[:, None]), dim=1)
        return self.net(x)[:, 0]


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
        self.band_gain = nn.Parameter(torch.zeros(()))  # weight of the band's own answer; 0: start at the seed
        self.register_buffer("offsets", torch.arange(-s.band_px, s.band_px + 1, dtype=torch.float32), persistent=False)
        band_channels = s.groups * len(self.offsets)
        self.temporal = TemporalFusion(band_channels, s.hidden, cell=s.temporal_cell)
        aux = 6  # band offset, centre − fill, seed validity, confidence, distance, fill (all pooled)
        self.refine = _Refinement(band_channels + s.feature_channels + aux)
        self.edge = _EdgeHead(s.in_channels)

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
        s = self.settings
        b, t, c, height, width = left.shape
        valid = torch.isfinite(seed)
        conf = valid.float() if seed_confidence is None else torch.where(valid, seed_confidence.float().clamp(0, 1), 0.0)
        filled, distance = fill_seed(seed)

        feats = self.features(torch.cat((left.flatten(0, 1), right.flatten(0, 1))))
        fl, fr = feats.unflatten(0, (2 * b, t)).chunk(2)  # [B, T, 32, h, w] each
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
        fused = self.temporal(bands.unflatten(0, (b, t)))
        k = len(self.offsets)
        band_mean = bands.unflatten(0, (b, t))[:, -1].reshape(b, s.groups, k, h, w).mean(1)
        probs = torch.softmax(band_mean * self.band_scale, dim=1)
        band_offset = (probs * self.offsets.reshape(1, -1, 1, 1)).sum(1, keepdim=True)  # px
        aux = torch.cat((band_offset / s.band_px, (centre - fill_q) / s.band_px, pool(valid.float()), pool(conf),
                         dist_q / _FAR_PX, fill_q / s.max_disp), dim=1)
        residual_q, logit_q = self.refine(torch.cat((fused, fl[:, -1], aux), dim=1))
        residual_q = residual_q + self.band_gain * (centre - fill_q + band_offset)[:, 0]
        up = lambda x: F.interpolate(x[:, None], size=(height, width), mode="bilinear", align_corners=False)[:, 0]  # noqa: E731
        disparity = filled + up(residual_q)
        disparity = disparity + self.edge(left[:, -1], disparity, valid.float(), conf, s.max_disp)
        confidence = torch.sigmoid(up(logit_q))
        if stages == "last":
            return disparity, confidence
        return disparity, confidence, coarse, up((centre + band_offset)[:, 0])
