"""Causal streaming inference for ActiveEventNet+ and the seeded network (DESIGN §6).

Each new bin pair costs one front-end pass (ActiveEventNet+: features … hourglass 1; the seeded network:
features); the per-bin results of the last T bins stay in a bounded deque, and only what follows them is
rerun. The output is the windowed model's output on the same T bins.
"""

from __future__ import annotations

from collections import deque

import torch

from .._errors import ShapeError
from ._models import ActiveEventNetPlus, _check_pair
from ._errors import ModelSettingsError


class StreamingActiveEventNetPlus:
    """Bin-by-bin predictor over an :class:`ActiveEventNetPlus`.

    Parameters
    ----------
    model : ActiveEventNetPlus
        Used as it is (put it in eval mode and on its device first); its ``settings.window`` decides
        the window. Causal: the output of :meth:`push` belongs to the bin just pushed and uses the last
        ``min(pushed, T)`` bins. Centred (the public code's evaluation window): the output belongs to
        the middle bin of the last T and is ``None`` until T bins have arrived (``lag_bins`` behind).

    Memory is bounded: at most T hourglass-1 volumes ``[B, D', H/4, W/4]`` are kept.
    """

    def __init__(self, model: ActiveEventNetPlus):
        if not isinstance(model, ActiveEventNetPlus):
            raise ModelSettingsError(f"model must be an ActiveEventNetPlus, got {type(model).__name__}")
        self.model = model
        self.num_bins = model.settings.num_bins
        self.centred = model.settings.window == "centred"
        self._cache: deque[torch.Tensor] = deque(maxlen=self.num_bins)
        self._hints: deque[tuple] = deque(maxlen=self.num_bins)  # (hints, confidence) per cached bin
        self._size: tuple[int, int] | None = None

    @property
    def lag_bins(self) -> int:
        """How many bins the returned disparity lags behind the newest pushed bin."""
        return self.num_bins - 1 - self.model.settings.reference_bin if self.centred else 0

    @property
    def cached_bins(self) -> int:
        """Number of bins currently held (≤ T)."""
        return len(self._cache)

    def reset(self) -> None:
        """Forget the cached bins (start of a new sequence)."""
        self._cache.clear()
        self._hints.clear()
        self._size = None

    @torch.no_grad()
    def push(self, left: torch.Tensor, right: torch.Tensor, *, hints=None, hint_confidence=None,
             guidance=None) -> torch.Tensor | None:
        """Add one bin pair ``[B, C, H, W]`` and return the disparity ``[B, H, W]`` (or None, see the class).

        ``hints``/``hint_confidence`` ``[B, H, W]`` guide this bin's cost volume (as per-bin hints of
        :meth:`ActiveEventNetPlus.forward`); they are cached with the bin, so later outputs keep them.
        """
        _check_pair(left, right, self.model.settings, temporal=False)
        size = tuple(left.shape[-2:])
        if self._size is not None and (size != self._size or left.shape[0] != self._cache[-1].shape[0]):
            raise ShapeError(f"left: shape {tuple(left.shape)} differs from the cached bins; call reset() first")
        guide = self.model._guide(hints, hint_confidence, guidance, (left.shape[0], *size), "[B, H, W]")
        _, hg1 = self.model.encode_bins(left, right, guide)
        self._cache.append(hg1)
        self._hints.append((hints, hint_confidence))
        self._size = size
        if self.centred and len(self._cache) < self.num_bins:
            return None
        ref_hints, ref_confidence = self._hints[self.model.reference_index(len(self._cache))]
        prior = self.model._prior(ref_hints, ref_confidence, guidance)
        return self.model.decode(torch.stack(tuple(self._cache), dim=1), size, prior=prior)


class StreamingActiveEventNetPlusSeeded:
    """Bin-by-bin predictor over an :class:`~hybridstereo.learned.ActiveEventNetPlusSeeded` (causal).

    Each :meth:`push` runs the features of the new bin pair only; the features of the last T bins stay in a
    bounded deque, and the band search around the new seed, the temporal cell and the refinement are rerun
    on them (the band follows each label's own seed, so it cannot be cached). The output equals the
    windowed network's on the last ``min(pushed, T)`` bins. Memory: at most T feature pairs
    ``[B, 32, H/4, W/4]``.

    Parameters
    ----------
    model : ActiveEventNetPlusSeeded
        Used as it is (eval mode, on its device).
    """

    def __init__(self, model):
        from ._seeded import ActiveEventNetPlusSeeded

        if not isinstance(model, ActiveEventNetPlusSeeded):
            raise ModelSettingsError(f"model must be an ActiveEventNetPlusSeeded, got {type(model).__name__}")
        self.model = model
        self.num_bins = model.settings.num_bins
        self._cache: deque[tuple[torch.Tensor, torch.Tensor]] = deque(maxlen=self.num_bins)
        self._shape: tuple | None = None

    @property
    def cached_bins(self) -> int:
        """Number of bins currently held (≤ T)."""
        return len(self._cache)

    def reset(self) -> None:
        """Forget the cached bins (start of a new sequence)."""
        self._cache.clear()
        self._shape = None

    @torch.no_grad()
    def add_bin(self, left: torch.Tensor, right: torch.Tensor, seed=None, seed_confidence=None) -> None:
        """Cache the features of one bin pair ``[B, C, H, W]`` without answering (e.g. a window's older bins)."""
        for name, x in (("left", left), ("right", right)):
            if not isinstance(x, torch.Tensor) or x.ndim != 4:
                raise ShapeError(f"{name}: expected a tensor [B, C, H, W], found "
                                 f"{tuple(x.shape) if isinstance(x, torch.Tensor) else type(x).__name__}")
        if self._shape is not None and tuple(left.shape) != self._shape:
            raise ShapeError(f"left: shape {tuple(left.shape)} differs from the cached bins {self._shape}; "
                             "call reset() first")
        # the windowed network's checks, on this bin as a window of one
        self.model._check(left[:, None], right[:, None], seed, seed_confidence)
        self._cache.append(self.model.encode_bin(left, right))
        self._shape = tuple(left.shape)

    @torch.no_grad()
    def push(self, left: torch.Tensor, right: torch.Tensor, seed: torch.Tensor, seed_confidence=None):
        """Add one bin pair ``[B, C, H, W]`` and return ``(disparity, confidence)`` ``[B, H, W]`` for it.

        ``seed`` / ``seed_confidence``: this bin's classical answer ``[B, H, W]`` (px, NaN = none) and its
        confidence (None: 1 where there is a seed).
        """
        self.add_bin(left, right, seed, seed_confidence)
        fl = torch.stack([f for f, _ in self._cache], dim=1)
        fr = torch.stack([f for _, f in self._cache], dim=1)
        return self.model.decode(fl, fr, left, seed, seed_confidence)
