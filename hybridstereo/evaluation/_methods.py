"""The methods ``hybridstereo eval`` compares, each adapted to one interface.

Every method reads, causally, the events it needs before the label time from the
recording (the bin itself, plus history for the projector phase, the
reconstruction or the temporal network) and returns float32 ``[H, W]`` disparity
with NaN where it gives no answer.
"""

from __future__ import annotations

import dataclasses
from typing import Callable

import numpy as np

from .._errors import ShapeError

#: Default disparity range of the classical matchers (px): f·B ≈ 20 px·m on the DAVIS346 rig,
#: so 96 px covers every depth beyond 0.21 m; OpenCV needs a multiple of 16.
CLASSICAL_MAX_DISP = 96


@dataclasses.dataclass
class StreamMethod:
    """A method that maps the left/right events of ``[t − history, t)`` to a disparity map.

    Attributes
    ----------
    name : str
    run : callable
        ``run(left, right, t_us, window_us, meta) -> float32 [H, W]``; ``meta`` is the
        recording's ``meta.json`` (e.g. the projector frequency), ``{}`` when it has none.
    history_us : int
        Events read before the bin's start (0: the bin only).
    num_bins : int
        Bins of ``window_us`` the method needs before ``t`` (labels without them are skipped).
    parameters : int or None
        Learned parameters (None for classical methods).
    device : str
    """

    name: str
    run: Callable
    history_us: int = 0
    num_bins: int = 1
    parameters: int | None = None
    device: str = "cpu"

    def predict(self, recording, t_us: int, window_us: int) -> np.ndarray:
        start = max(0, t_us - max(self.num_bins * window_us, window_us + self.history_us))
        left = recording.events("left", start, t_us)
        right = recording.events("right", start, t_us)
        meta = getattr(recording, "meta", {}) or {}
        return np.asarray(self.run(left, right, t_us, window_us, meta), dtype=np.float32)


def _sgbm(max_disp: int) -> StreamMethod:
    from ..classical import sgm

    return StreamMethod("sgbm", lambda l, r, t, w, meta: sgm(l, r, times_us=t, window_us=w, max_disp=max_disp))


def _sgm_reconstruction(max_disp: int) -> StreamMethod:
    from ..classical import ReconstructionSettings, sgm_on_reconstruction

    settings = ReconstructionSettings()
    # the high-pass forgets events older than a few 1/α: read 5 time constants of history
    history_us = int(5.0 / settings.alpha_per_us)
    return StreamMethod("sgm_recon",
                        lambda l, r, t, w, meta: sgm_on_reconstruction(l, r, t, settings=settings, max_disp=max_disp),
                        history_us=history_us)


def _census(max_disp: int) -> StreamMethod:
    from ..classical import census_sgm

    return StreamMethod("census", lambda l, r, t, w, meta: census_sgm(l, r, times_us=t, window_us=w, max_disp=max_disp))


def _census_pattern(max_disp: int) -> StreamMethod:
    from ..classical import pattern_sgm

    def run(left, right, t_us, window_us, meta):
        # a known projector frequency is used as is; otherwise it is estimated from the events
        return pattern_sgm(left, right, t_us, window_us, f_mod=meta.get("projector_frequency_hz"),
                           max_disp=max_disp)

    # pattern_sgm estimates each bin's projector phase from the 0.5 s before its end
    return StreamMethod("census_pattern", run, history_us=500_000)


def _learned(model: str, *, weights=None, precision: str = "fp32", device: str = "cpu", guided: bool = False,
             max_disp: int = CLASSICAL_MAX_DISP) -> StreamMethod:
    from ..learned import classical_hints, predict
    from ..learned._predict import _resolve_model

    # as predict(model=...) resolves it: missing shipped weights raise MissingWeightsError saying how to
    # train them; a file holding the other network raises WeightsError
    network = _resolve_model(model, weights, None).eval()
    num_bins = int(getattr(network.settings, "num_bins", 1))
    n_params = sum(p.numel() for p in network.parameters())
    network = network.to(device)

    def run(left, right, t_us, window_us, meta):
        hints = confidence = None
        if guided:  # census_pattern first; its answers (and confidence) guide the network's cost volume
            hints, confidence = classical_hints(left, right, t_us, window_us, method="census_pattern",
                                                f_mod=meta.get("projector_frequency_hz"), max_disp=max_disp)
        return predict(left, right, model=network, times_us=t_us, window_us=window_us, precision=precision,
                       device=device, hints=hints, hint_confidence=confidence)

    # guided: census_pattern estimates each bin's projector phase from the 0.5 s before its end
    return StreamMethod(f"{model}_guided" if guided else model, run, history_us=500_000 if guided else 0,
                        num_bins=num_bins, parameters=n_params, device=str(device))


#: Method name → factory; factories take the options of :func:`make_method`.
METHOD_NAMES = ("sgbm", "sgm_recon", "census", "census_pattern", "activeeventnet", "activeeventnet_plus",
                "activeeventnet_guided", "activeeventnet_plus_guided")


def make_method(name: str, *, max_disp: int = CLASSICAL_MAX_DISP, weights=None, precision: str = "fp32",
                device: str = "cpu") -> StreamMethod:
    """Build one of :data:`METHOD_NAMES`.

    ``max_disp`` is the classical matchers' search range (the networks keep their own);
    ``weights``/``precision``/``device`` apply to the learned methods (``weights=None``:
    the shipped weights of the network, e.g. ``activeeventnet.safetensors`` for
    ``activeeventnet_guided``; missing shipped weights raise
    :class:`~hybridstereo.learned.MissingWeightsError` saying how to train them).
    ``*_guided`` runs ``census_pattern`` first and passes its answers and confidence to the
    network as hints (Gaussian cost-volume modulation, :class:`~hybridstereo.learned.GuidanceSettings`
    defaults: k = 10, c = 1); ``max_disp`` is then the hint matcher's range.
    """
    if name in ("sgbm", "sgm_recon", "census", "census_pattern"):
        factory = {"sgbm": _sgbm, "sgm_recon": _sgm_reconstruction, "census": _census,
                   "census_pattern": _census_pattern}[name]
        return factory(max_disp)
    if name in ("activeeventnet", "activeeventnet_plus"):
        return _learned(name, weights=weights, precision=precision, device=device)
    if name in ("activeeventnet_guided", "activeeventnet_plus_guided"):
        return _learned(name.removesuffix("_guided"), weights=weights, precision=precision, device=device,
                        guided=True, max_disp=max_disp)
    raise ShapeError(f"unknown method {name!r}; choose from {', '.join(METHOD_NAMES)}")
