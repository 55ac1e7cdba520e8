"""ActiveEventNet and ActiveEventNet+ (DESIGN §6), assembled from the parts in this package.

Both take the input representation as the network sees it (e.g. the ImageNet-normalised event image
of :func:`hybridstereo.representations.paper_image`): normalisation is the caller's explicit step,
never done inside ``forward``. ``forward`` returns the last stage's disparity ``[B, H, W]`` (float,
pixels at full resolution) whatever the train/eval mode; ``stages="all"`` returns the four stage
disparities the training loss needs, ``stages="train"`` the same with the three intermediate stages
regressed at 1/4 resolution and upsampled (:meth:`Heads.coarse_stage`: the loss at a quarter of the
head cost).
"""

from __future__ import annotations

from dataclasses import fields, replace

import torch
from torch import nn

from .._errors import ShapeError
from ._aggregation import CostRefinement, Heads, Hourglass
from ._cost_volume import CostVolume
from ._errors import ModelSettingsError
from ._features import FeatureNet
from ._guidance import check_guidance, check_hints, modulate_cost, output_prior, prepare_guide
from ._settings import ActiveEventNetPlusSettings, ActiveEventNetSettings
from ._temporal import TemporalFusion

STAGES = ("last", "all", "train")


def _settings(cls, settings, kwargs):
    unknown = sorted(set(kwargs) - {f.name for f in fields(cls)})
    if unknown:
        raise ModelSettingsError(f"unknown setting(s) {unknown} for {cls.__name__}; fields: "
                                 f"{[f.name for f in fields(cls)]}")
    if settings is None:
        return cls(**kwargs)
    if not isinstance(settings, cls):
        raise ModelSettingsError(f"settings must be a {cls.__name__}, got {type(settings).__name__}")
    return replace(settings, **kwargs) if kwargs else settings


def _check_pair(left, right, settings, *, temporal: bool):
    rank = 5 if temporal else 4
    layout = "[B, T, C, H, W]" if temporal else "[B, C, H, W]"
    for name, x in (("left", left), ("right", right)):
        if not isinstance(x, torch.Tensor):
            raise ShapeError(f"{name}: expected a torch.Tensor {layout}, found {type(x).__name__}")
        if x.ndim != rank:
            raise ShapeError(f"{name}: expected {layout}, found shape {tuple(x.shape)}")
        if x.shape[-3] != settings.in_channels:
            raise ShapeError(f"{name}: expected C = in_channels = {settings.in_channels}, found shape {tuple(x.shape)}")
        if not x.is_floating_point():
            raise ShapeError(f"{name}: expected a floating-point tensor, found dtype {x.dtype}")
    if left.shape != right.shape:
        raise ShapeError(f"left and right must have the same shape, found {tuple(left.shape)} and {tuple(right.shape)}")
    height, width = left.shape[-2:]
    if height % 16 or width % 16:
        raise ShapeError(f"left: H and W must be multiples of 16 (pad the input), found {height}x{width}")
    if width // 4 < settings.num_disp:
        raise ShapeError(f"left: W/4 = {width // 4} must be >= max_disp/4 = {settings.num_disp}")


def _check_stages(stages):
    if stages not in STAGES:
        raise ModelSettingsError(f"stages must be one of {STAGES}, got {stages!r}")


class _Backbone(nn.Module):
    """Parts shared by both networks: features, cost volume, dres0/dres1, three hourglasses, four heads."""

    def __init__(self, settings: ActiveEventNetSettings):
        super().__init__()
        self.settings = settings
        c = settings.num_disp
        self.features = FeatureNet(in_channels=settings.in_channels, conv=settings.conv)
        self.cost_volume = CostVolume(c, kind=settings.cost_volume, reference_loop=settings.reference_loop,
                                      disparity_chunk=settings.disparity_chunk)
        self.refine = CostRefinement(c, conv=settings.conv)
        self.hourglasses = nn.ModuleList([Hourglass(c, conv=settings.conv) for _ in range(3)])
        self.heads = Heads(c, settings.max_disp)

    def matching_cost(self, left, right, guide=None):
        """Refined cost ``cost0`` ``[N, D', H/4, W/4]`` of one bin pair ``[N, C, H, W]``.

        ``guide``: ``(hints_q, validity, settings)``, the pooled hints ``[N, H/4, W/4]`` and the
        :class:`GuidanceSettings` that modulate the cost volume before the refinement (see ``_guidance``);
        None leaves it as it is.
        """
        cost = self.cost_volume(self.features(left), self.features(right))
        if guide is not None:
            hints_q, validity, settings = guide
            cost = modulate_cost(cost, hints_q, validity, k=settings.k, c=settings.c)
        return self.refine(cost)

    def _guide(self, hints, hint_confidence, guidance, shape, layout):
        """Check hints of ``shape`` and pool them to the cost-volume grid.

        None when there are no hints or ``guidance.where == "output"`` (the cost stays as it is).
        """
        settings = check_guidance(guidance)
        hints, hint_confidence = check_hints(hints, hint_confidence, shape, layout)
        if hints is None or settings.where == "output":
            return None
        hints = hints.flatten(0, -3)
        conf = None if hint_confidence is None else hint_confidence.flatten(0, -3)
        return (*prepare_guide(hints, conf, settings, self.settings.max_disp), settings)

    def _prior(self, hints, hint_confidence, guidance):
        """Output-stage log-prior ``[B, max_disp, H, W]`` from checked ``[B, H, W]`` hints.

        None when there are no hints or ``guidance.where == "cost"``.
        """
        settings = check_guidance(guidance)
        if hints is None or settings.where == "cost":
            return None
        return output_prior(hints, hint_confidence, max_disp=self.settings.max_disp, k=settings.k, c=settings.c,
                            min_confidence=settings.min_confidence)

    def _regress(self, stage_costs, size, stages, prior=None):
        last = Heads.num_stages - 1
        if stages == "last":
            return self.heads.stage(last, stage_costs[-1], size, prior)[0]
        if stages == "train":
            return [*(self.heads.coarse_stage(i, cost, size) for i, cost in enumerate(stage_costs[:last])),
                    self.heads.stage(last, stage_costs[last], size, prior)[0]]
        return [self.heads.stage(i, cost, size, prior)[0] for i, cost in enumerate(stage_costs)]


class ActiveEventNet(_Backbone):
    """ActiveEventNet: MobileNet features, gated cost volume, 2-D hourglass aggregation, soft-argmin.

    Parameters
    ----------
    settings : ActiveEventNetSettings, optional
    **kwargs
        Fields of :class:`ActiveEventNetSettings` (override those of ``settings``), e.g.
        ``ActiveEventNet(cost_volume="dynamic", reference_loop=False, max_disp=192)``.

    The constructor allocates randomly initialised weights and touches no file; load weights with
    :func:`hybridstereo.learned.load_weights`.
    """

    def __init__(self, settings: ActiveEventNetSettings | None = None, **kwargs):
        super().__init__(_settings(ActiveEventNetSettings, settings, kwargs))

    def stage_costs(self, left, right, guide=None):
        """The four 1/4-resolution stage costs (cost0, hg1, hg2, hg3), each ``[B, D', H/4, W/4]``."""
        costs = [self.matching_cost(left, right, guide)]
        for hourglass in self.hourglasses:
            costs.append(hourglass(costs[-1]))
        return costs

    def forward(self, left: torch.Tensor, right: torch.Tensor, *, stages: str = "last", hints=None,
                hint_confidence=None, guidance=None):
        """Disparity of the left view.

        Parameters
        ----------
        left, right : Tensor, shape (B, C, H, W)
            Input representations; H and W multiples of 16, W/4 >= max_disp/4.
        stages : {"last", "all", "train"}
            ``"last"``: the final stage only; ``"all"``: the four stages (for the loss); ``"train"``:
            the four, the first three at 1/4 resolution upsampled (cheaper loss).
        hints : Tensor, shape (B, H, W), optional
            Disparity hints in full-resolution pixels (NaN = none), e.g. from the classical track;
            they weigh the output probabilities and/or the cost volume (``guidance.where``; see
            ``hybridstereo.learned._guidance``).
            None: the unguided network, bit-identical to calling it without the argument.
        hint_confidence : Tensor, shape (B, H, W), optional
            Confidence of each hint in [0, 1] (None: 1).
        guidance : GuidanceSettings, optional
            Gain, width, pooling and place of the modulation (None: k = 10, c = 1, at the output).

        Returns
        -------
        disparity : Tensor, shape (B, H, W), or a list of 4 of them
        """
        _check_pair(left, right, self.settings, temporal=False)
        _check_stages(stages)
        guide = self._guide(hints, hint_confidence, guidance, (left.shape[0], *left.shape[-2:]), "[B, H, W]")
        costs = self.stage_costs(left, right, guide) if stages != "last" else self._last_costs(left, right, guide)
        return self._regress(costs, left.shape[-2:], stages, self._prior(hints, hint_confidence, guidance))

    def _last_costs(self, left, right, guide=None):
        x = self.matching_cost(left, right, guide)
        for hourglass in self.hourglasses:
            x = hourglass(x)
        return [x]

    def disparity_and_confidence(self, left: torch.Tensor, right: torch.Tensor, *, hints=None,
                                 hint_confidence=None, guidance=None):
        """Last-stage disparity and its peak softmax probability (a confidence in (0, 1]), both ``[B, H, W]``.

        ``hints``, ``hint_confidence``, ``guidance``: as in :meth:`forward`.
        """
        _check_pair(left, right, self.settings, temporal=False)
        guide = self._guide(hints, hint_confidence, guidance, (left.shape[0], *left.shape[-2:]), "[B, H, W]")
        return self.heads.stage(Heads.num_stages - 1, self._last_costs(left, right, guide)[0], left.shape[-2:],
                                self._prior(hints, hint_confidence, guidance))


class ActiveEventNetPlus(_Backbone):
    """ActiveEventNet+: per-bin front end (features … hourglass 1), temporal fusion, hourglasses 2–3.

    Parameters
    ----------
    settings : ActiveEventNetPlusSettings, optional
    **kwargs
        Fields of :class:`ActiveEventNetPlusSettings`, e.g. ``temporal_cell="etc"``, ``num_bins=3``,
        ``bidirectional=False``, ``window="causal"``.

    Stage costs: stage 0 is the reference bin's ``cost0``, stage 1 the fused volume, stages 2 and 3 the
    outputs of hourglasses 2 and 3. With a causal window any ``1 <= T`` bins are accepted (the
    streaming predictor starts with fewer); a centred window needs exactly ``num_bins``.
    """

    def __init__(self, settings: ActiveEventNetPlusSettings | None = None, **kwargs):
        super().__init__(_settings(ActiveEventNetPlusSettings, settings, kwargs))
        s = self.settings
        self.temporal = TemporalFusion(s.num_disp, s.hidden, cell=s.temporal_cell, bidirectional=s.bidirectional,
                                       residual=s.temporal_residual)

    def encode_bins(self, left: torch.Tensor, right: torch.Tensor, guide=None):
        """Per-bin front end of ``[N, C, H, W]`` pairs: ``(cost0, hg1)``, each ``[N, D', H/4, W/4]``.

        ``guide``: pooled hints ``(hints_q, validity, settings)`` (see :meth:`matching_cost`) or None.
        """
        cost0 = self.matching_cost(left, right, guide)
        return cost0, self.hourglasses[0](cost0)

    def decode(self, sequence: torch.Tensor, size, *, reference_cost0: torch.Tensor | None = None,
               stages: str = "last", prior: torch.Tensor | None = None):
        """Fuse the per-bin hourglass-1 outputs ``[B, T, D', h, w]`` and regress (see :meth:`forward`).

        ``reference_cost0`` (the reference bin's ``cost0``) is needed only for ``stages="all"``/``"train"``;
        ``prior``: the output-stage guidance log-prior ``[B, max_disp, H, W]`` (see ``_guidance``) or None.
        """
        fused = self.temporal(sequence, self.reference_index(sequence.shape[1]))
        x2 = self.hourglasses[1](fused)
        x3 = self.hourglasses[2](x2)
        costs = [reference_cost0, fused, x2, x3] if stages != "last" else [x3]
        return self._regress(costs, size, stages, prior)

    def reference_index(self, t: int) -> int:
        """Index of the bin a window of ``t`` bins answers for (causal: the newest)."""
        return self.settings.reference_bin if self.settings.window == "centred" else t - 1

    def reference_prior(self, hints, hint_confidence, guidance, t: int):
        """Output-stage log-prior from the reference bin's hints (``[B, H, W]`` or per bin ``[B, T, H, W]``)."""
        if isinstance(hints, torch.Tensor) and hints.ndim == 4:
            ref = self.reference_index(t)
            hints = hints[:, ref]
            hint_confidence = None if hint_confidence is None else hint_confidence[:, ref]
        return self._prior(hints, hint_confidence, guidance)

    def forward(self, left: torch.Tensor, right: torch.Tensor, *, stages: str = "last", hints=None,
                hint_confidence=None, guidance=None):
        """Disparity of the left view at the reference bin.

        Parameters
        ----------
        left, right : Tensor, shape (B, T, C, H, W)
            T time bins, oldest first.
        stages : {"last", "all", "train"}
        hints : Tensor, shape (B, H, W) or (B, T, H, W), optional
            Disparity hints in full-resolution pixels (NaN = none): one map per sample or one per bin.
            At the cost stage they modulate the cost volume of the bins ``guidance.bins`` names (per-bin
            maps: each its own bin); at the output stage the reference bin's map weighs the output.
            None: the unguided network, bit-identical to calling it without the argument.
        hint_confidence : Tensor, same shape as ``hints``, optional
            Confidence in [0, 1] (None: 1).
        guidance : GuidanceSettings, optional
            None: k = 10, c = 1, at the output.

        Returns
        -------
        disparity : Tensor, shape (B, H, W), or a list of 4 of them
        """
        _check_stages(stages)
        sequence, reference = self.encode_window(left, right, hints=hints, hint_confidence=hint_confidence,
                                                 guidance=guidance)
        prior = self.reference_prior(hints, hint_confidence, guidance, left.shape[1])
        return self.decode(sequence, left.shape[-2:], reference_cost0=reference, stages=stages, prior=prior)

    def encode_window(self, left: torch.Tensor, right: torch.Tensor, *, hints=None, hint_confidence=None,
                      guidance=None):
        """Front end of every bin: hourglass-1 outputs ``[B, T, D', h, w]`` and the reference bin's ``cost0``.

        Arguments as in :meth:`forward`.
        """
        _check_pair(left, right, self.settings, temporal=True)
        b, t = left.shape[:2]
        if self.settings.window == "centred" and t != self.settings.num_bins:
            raise ShapeError(f"left: a centred window needs T = num_bins = {self.settings.num_bins}, found T = {t}")
        ref = self.reference_index(t)
        guide = None
        if hints is not None:
            size = tuple(left.shape[-2:])
            per_bin = isinstance(hints, torch.Tensor) and hints.ndim == 4
            shape, layout = ((b, t, *size), "[B, T, H, W]") if per_bin else ((b, *size), "[B, H, W]")
            hints, hint_confidence = check_hints(hints, hint_confidence, shape, layout)
            if not per_bin:  # one map per sample: the bins guidance.bins names get it, the others none
                guided = range(t) if check_guidance(guidance).bins == "all" else (ref,)
                nan = torch.full_like(hints, float("nan"))
                hints = torch.stack([hints if i in guided else nan for i in range(t)], dim=1)
                if hint_confidence is not None:
                    hint_confidence = hint_confidence.unsqueeze(1).expand(b, t, *size)
            guide = self._guide(hints, hint_confidence, guidance, (b, t, *size), "[B, T, H, W]")
        else:
            check_hints(None, hint_confidence, (), "")  # confidence without hints is an error
            check_guidance(guidance)
        cost0, hg1 = self.encode_bins(left.flatten(0, 1), right.flatten(0, 1), guide)
        reference = cost0.unflatten(0, (b, t))[:, ref]
        return hg1.unflatten(0, (b, t)), reference
