"""Events + frames: the joint framework of the paper's extension.

A frame branch (the same feature extractor design on grey or colour APS frames) builds its own
cost volume; :class:`CostFusion` merges it into ActiveEventNet+'s temporally fused event volume
with attention weights computed per pixel and disparity from both volumes and the frame's age.
Frames arrive at their own rate, so the newest frame before the label time is used, however old
it is; a missing frame (or one older than ``max_frame_age_us``) leaves the event path alone —
exactly, not approximately: the output is then the events-only ActiveEventNet+'s with the same
weights.

Shapes: event bins ``[B, T, C, H, W]``, frames ``[B, C_f, H, W]`` (normalised float, see
:func:`frames_to_tensor`), ages ``[B]`` in µs, volumes ``[B, D', H/4, W/4]``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from .._errors import ShapeError
from ._aggregation import CostRefinement
from ._blocks import conv_bn
from ._cost_volume import COST_VOLUMES, CostVolume
from ._errors import ModelSettingsError
from ._features import FeatureNet
from ._models import ActiveEventNetPlus, _check_stages, _settings
from ._settings import MAX_CHANNELS, ActiveEventNetPlusSettings, _choice, _positive_int

MODALITIES = ("events", "frames", "events+frames")
#: Grey-level normalisation of APS frames (ImageNet's grey mean and std).
FRAME_MEAN, FRAME_STD = 0.449, 0.226


@dataclass(frozen=True)
class ActiveEventNetPlusFusionSettings(ActiveEventNetPlusSettings):
    """Settings of :class:`ActiveEventNetPlusFusion` (all of ActiveEventNet+ plus the frame branch).

    Attributes
    ----------
    modality : str
        ``"events+frames"`` (fusion), ``"events"`` (the frame branch is never run) or ``"frames"``
        (the frame cost volume replaces the event volume: the frames-only baseline).
    frame_channels : int
        1 for grey APS frames, 3 for colour.
    frame_cost_volume : str
        Cost volume kind of the frame branch (see ``_cost_volume``). Default ``"correlation"``: dense
        frames match well on plain feature correlation, and it keeps the branch to about a tenth of
        an event front end (the gated Conv3d volume would cost a whole one; ``"dynamic"`` is offered).
    age_scale_us : float
        Frame ages enter the attention as ``log(1 + age / age_scale_us)``.
    max_frame_age_us : int
        A frame older than this counts as missing.
    """

    modality: str = "events+frames"
    frame_channels: int = 1
    frame_cost_volume: str = "correlation"
    age_scale_us: float = 100_000.0
    max_frame_age_us: int = 250_000

    def __post_init__(self):
        super().__post_init__()
        _choice("modality", self.modality, MODALITIES)
        _positive_int("frame_channels", self.frame_channels, maximum=MAX_CHANNELS)
        _choice("frame_cost_volume", self.frame_cost_volume, COST_VOLUMES)
        if not (isinstance(self.age_scale_us, (int, float)) and self.age_scale_us > 0):
            raise ModelSettingsError(f"age_scale_us must be a positive number, got {self.age_scale_us!r}")
        _positive_int("max_frame_age_us", self.max_frame_age_us, minimum=0)


class CostFusion(nn.Module):
    """``fused = E + a ⊙ (F − E)`` with ``a = σ(net([E, F, log(1 + age/scale)]))`` per pixel and disparity.

    ``E``, ``F``: event and frame volumes ``[B, D', h, w]``; ``age_us`` ``[B]``. The last bias starts
    at −2 (a ≈ 0.12) so an untrained fusion leans on the events.
    """

    def __init__(self, channels: int, *, age_scale_us: float):
        super().__init__()
        self.age_scale_us = float(age_scale_us)
        c = channels
        self.attend = nn.Sequential(*conv_bn(2 * c + 1, c, 3), nn.ReLU(inplace=True), nn.Conv2d(c, c, 1))
        nn.init.constant_(self.attend[-1].bias, -2.0)

    def weights(self, events: torch.Tensor, frames: torch.Tensor, age_us: torch.Tensor) -> torch.Tensor:
        """Attention ``a`` in (0, 1) on the frame volume, ``[B, D', h, w]``."""
        age = torch.log1p(age_us.to(events.dtype).clamp(min=0) / self.age_scale_us)
        age = age.reshape(-1, 1, 1, 1).expand(-1, 1, *events.shape[-2:])
        return torch.sigmoid(self.attend(torch.cat((events, frames, age), dim=1)))

    def forward(self, events: torch.Tensor, frames: torch.Tensor, age_us: torch.Tensor) -> torch.Tensor:
        return events + self.weights(events, frames, age_us) * (frames - events)


class ActiveEventNetPlusFusion(ActiveEventNetPlus):
    """ActiveEventNet+ with a frame branch and asynchronous attention fusion (see the module docstring).

    The event part's parameters have the same names as in :class:`ActiveEventNetPlus`, so an
    events-only model's weights load into it (``strict=False`` leaves the frame branch as it is).
    """

    def __init__(self, settings: ActiveEventNetPlusFusionSettings | None = None, **kwargs):
        settings = _settings(ActiveEventNetPlusFusionSettings, settings, kwargs)
        super().__init__(settings)
        s, c = self.settings, self.settings.num_disp
        self.frame_features = FeatureNet(in_channels=s.frame_channels, conv=s.conv)
        self.frame_cost_volume = CostVolume(c, kind=s.frame_cost_volume, disparity_chunk=s.disparity_chunk)
        self.frame_refine = CostRefinement(c, conv=s.conv)
        self.fusion = CostFusion(c, age_scale_us=s.age_scale_us)

    def frame_cost(self, frames_left: torch.Tensor, frames_right: torch.Tensor) -> torch.Tensor:
        """Refined frame cost volume ``[B, D', H/4, W/4]`` of a frame pair ``[B, C_f, H, W]``."""
        return self.frame_refine(self.frame_cost_volume(self.frame_features(frames_left),
                                                        self.frame_features(frames_right)))

    def _check_frames(self, frames_left, frames_right, frame_age_us, batch: int, size):
        s = self.settings
        for name, f in (("frames_left", frames_left), ("frames_right", frames_right)):
            if not isinstance(f, torch.Tensor) or not f.is_floating_point():
                raise ShapeError(f"{name}: expected a float torch.Tensor [B, {s.frame_channels}, H, W]; "
                                 f"convert uint8 frames with frames_to_tensor")
            if tuple(f.shape) != (batch, s.frame_channels, *size):
                raise ShapeError(f"{name}: expected shape {(batch, s.frame_channels, *size)}, found {tuple(f.shape)}")
        if frame_age_us is None:
            return torch.zeros(batch, device=frames_left.device)
        age = torch.as_tensor(frame_age_us, dtype=torch.float32, device=frames_left.device).reshape(-1)
        if age.numel() != batch:
            raise ShapeError(f"frame_age_us: expected {batch} ages (µs), found {age.numel()}")
        if bool((age < 0).any()):
            raise ShapeError("frame_age_us: a frame newer than its label (negative age) would leak the future")
        return age

    def forward(self, left, right, *, frames_left=None, frames_right=None, frame_age_us=None,
                stages: str = "last", hints=None, hint_confidence=None, guidance=None):
        """Disparity of the left view at the reference bin.

        Parameters
        ----------
        left, right : Tensor, shape (B, T, C, H, W), or None for ``modality="frames"``
            Event bins, oldest first.
        frames_left, frames_right : Tensor, shape (B, C_f, H, W), optional
            The newest frame pair at or before the label time, normalised (:func:`frames_to_tensor`).
            None (or every frame too old): the events-only path, identical to ActiveEventNet+.
        frame_age_us : array-like, shape (B,), optional
            Label time minus frame time, µs (None: 0). Samples whose frame is older than
            ``max_frame_age_us`` use the events-only volume.
        stages, hints, hint_confidence, guidance
            As in :meth:`ActiveEventNetPlus.forward` (hints guide the event volumes).
        """
        s = self.settings
        if s.modality == "frames":
            return self._frames_only(frames_left, frames_right, stages)
        if frames_left is None and frames_right is None or s.modality == "events":
            return super().forward(left, right, stages=stages, hints=hints, hint_confidence=hint_confidence,
                                   guidance=guidance)
        _check_stages(stages)
        b, size = left.shape[0], tuple(left.shape[-2:])
        age = self._check_frames(frames_left, frames_right, frame_age_us, b, size)
        fresh = age <= s.max_frame_age_us
        if not bool(fresh.any()):
            return super().forward(left, right, stages=stages, hints=hints, hint_confidence=hint_confidence,
                                   guidance=guidance)
        sequence, reference = self.encode_window(left, right, hints=hints, hint_confidence=hint_confidence,
                                                 guidance=guidance)
        events = self.temporal(sequence, self.reference_index(sequence.shape[1]))
        idx = fresh.nonzero().flatten()
        fused = self.fusion(events[idx], self.frame_cost(frames_left[idx], frames_right[idx]), age[idx])
        events = events.index_copy(0, idx, fused) if idx.numel() < b else fused
        x2 = self.hourglasses[1](events)
        x3 = self.hourglasses[2](x2)
        costs = [reference, events, x2, x3] if stages != "last" else [x3]
        return self._regress(costs, size, stages, self.reference_prior(hints, hint_confidence, guidance, left.shape[1]))

    def _frames_only(self, frames_left, frames_right, stages):
        _check_stages(stages)
        if frames_left is None or frames_right is None:
            raise ShapeError("modality 'frames' needs frames_left and frames_right")
        b, size = frames_left.shape[0], tuple(frames_left.shape[-2:])
        self._check_frames(frames_left, frames_right, None, b, size)
        if size[0] % 16 or size[1] % 16:
            raise ShapeError(f"frames_left: H and W must be multiples of 16 (pad the input), found {size}")
        cost0 = self.frame_cost(frames_left, frames_right)
        costs = [cost0]
        for hourglass in self.hourglasses:
            costs.append(hourglass(costs[-1]))
        return self._regress(costs if stages != "last" else costs[-1:], size, stages)


def frames_to_tensor(frames, *, channels: int = 1) -> torch.Tensor:
    """uint8 frames ``[H, W]``, ``[N, H, W]`` or ``[N, H, W, 3]`` → normalised float ``[N, C_f, H, W]``.

    Grey frames are scaled to [0, 1] and normalised with :data:`FRAME_MEAN`/:data:`FRAME_STD`;
    ``channels=3`` repeats a grey frame (or takes colour frames as they are).
    """
    a = np.asarray(frames)
    if a.dtype != np.uint8:
        raise ShapeError(f"frames: expected uint8 APS frames, found dtype {a.dtype}")
    if a.ndim == 2:
        a = a[None]
    if a.ndim == 3:
        a = a[:, None]
    elif a.ndim == 4 and a.shape[-1] in (1, 3):
        a = a.transpose(0, 3, 1, 2)
    else:
        raise ShapeError(f"frames: expected [H, W], [N, H, W] or [N, H, W, 3], found shape {a.shape}")
    x = (torch.from_numpy(np.ascontiguousarray(a)).float() / 255.0 - FRAME_MEAN) / FRAME_STD
    if x.shape[1] == channels:
        return x
    if x.shape[1] == 1:
        return x.expand(-1, channels, -1, -1).contiguous()
    raise ShapeError(f"frames: {x.shape[1]}-channel frames for a {channels}-channel frame branch")
