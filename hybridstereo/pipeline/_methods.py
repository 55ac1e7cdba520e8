"""The methods a run can use: the evaluation's methods, with the history each needs and uses.

Every method comes from :func:`hybridstereo.evaluation.make_method`, so ``run`` and ``eval``
compute the same maps from the same events. On top, a run knows for each method

- the history it **uses**: events read before an output time ``t`` (``[t − used, t)``), e.g.
  census_pattern's 0.5 s of projector phase;
- the history it **needs**: below it the method cannot answer (census_pattern estimates the
  projector frequency from events spanning ≥ 0.1 s when it is not given; a network needs all its bins).

Outputs start when the needed history is there; those with less than the used history are
flagged in ``run.json``.
"""

from __future__ import annotations

import dataclasses
import json
from typing import Callable

import numpy as np

from ._errors import RunError

#: Bin length of the classical methods and of networks whose weights store none (µs): the
#: label period (20 Hz) of the simulated data the shipped networks were trained on.
DEFAULT_WINDOW_US = 50_000
#: History census_pattern needs to estimate the projector frequency when it is not given: its
#: events must span one period of ``classical.estimate_modulation``'s lowest frequency (10 Hz,
#: 0.1 s), plus up to half a period of that frequency between the first event and the bin's start.
PATTERN_NEEDED_US = 150_000
#: Order in which ``method="auto"`` tries methods: census_pattern is the most accurate on the
#: pixels it answers (README, "The paper's experiments"); census and SGBM are faster fallbacks.
#: The networks are not tried: on this project's measurements they do not yet beat census_pattern
#: on its pixels; name them explicitly.
AUTO_METHODS = ("census_pattern", "census", "sgbm")
_CLASSICAL_WITH_CONFIDENCE = ("sgbm", "census", "census_pattern")


def _method_names() -> tuple[str, ...]:
    from ..evaluation import METHOD_NAMES

    return tuple(METHOD_NAMES)


def _weights_field(model: str, weights, entry: str, field: str):
    """``field`` of the JSON ``entry`` of a weights file's metadata (None when absent or unreadable)."""
    from safetensors import SafetensorError, safe_open

    from ..learned import shipped_weights_path

    path = shipped_weights_path(model) if weights is None else weights
    try:
        with safe_open(str(path), framework="np") as fh:
            meta = dict(fh.metadata() or {})
        value = json.loads(meta.get(entry, "{}")).get(field)
    except (OSError, SafetensorError, ValueError, AttributeError):
        return None  # make_method reports a missing or broken file
    return value if isinstance(value, (int, float)) and not isinstance(value, bool) and value > 0 else None


def training_window_us(model: str, weights=None) -> int | None:
    """The bin length a network was trained with, as its weights file stores it (None: not stored)."""
    window = _weights_field(model, weights, "train_settings", "window_us")
    return None if window is None else int(window)


@dataclasses.dataclass
class RunMethod:
    """One method as a run uses it.

    Attributes
    ----------
    name : str
    stream_method : hybridstereo.evaluation.StreamMethod
        What ``eval`` runs.
    window_us : int
        Bin length used.
    used_us, needed_us : int
        History read before each output, and the least with which the method answers (µs).
    confidence_run : callable or None
        ``run(left, right, t_us, window_us, meta) -> (disparity, confidence)`` for methods that
        have a confidence; the disparity equals ``stream_method.run``'s.
    max_disp : float
        Top of the disparity range the method answers in (px; the colour range of figures).
    """

    name: str
    stream_method: object
    window_us: int
    used_us: int
    needed_us: int
    confidence_run: Callable | None = None
    max_disp: float = 96.0

    def describe(self) -> dict:
        m = self.stream_method
        return {"name": self.name, "window_us": self.window_us, "used_history_us": self.used_us,
                "needed_history_us": self.needed_us, "parameters": m.parameters, "device": m.device,
                "precision": m.precision, "key": json.loads(json.dumps(m.key, default=str)),
                "confidence": self.confidence_run is not None}

    def predict(self, view, t_us: int):
        """``(disparity [H, W] float32, confidence or None)`` at ``t_us`` from ``view``'s events."""
        if self.confidence_run is None:
            return self.stream_method.predict(view, int(t_us), self.window_us), None
        start = max(0, int(t_us) - self.used_us)  # as StreamMethod.predict reads
        left = view.events("left", start, int(t_us))
        right = view.events("right", start, int(t_us))
        disparity, confidence = self.confidence_run(left, right, int(t_us), self.window_us, view.meta)
        return np.asarray(disparity, dtype=np.float32), np.asarray(confidence, dtype=np.float32)


def _confidence_run(name: str, max_disp: int):
    from ..classical import census_sgm, pattern_sgm, sgm

    if name == "sgbm":
        return lambda l, r, t, w, meta: sgm(l, r, times_us=t, window_us=w, max_disp=max_disp, return_confidence=True)
    if name == "census":
        return lambda l, r, t, w, meta: census_sgm(l, r, times_us=t, window_us=w, max_disp=max_disp,
                                                   return_confidence=True)
    return lambda l, r, t, w, meta: pattern_sgm(l, r, t, w, f_mod=meta.get("projector_frequency_hz"),
                                                max_disp=max_disp, return_confidence=True)


def build_method(name: str, *, window_us: int | None = None, f_mod_known: bool = False, max_disp: int = 96,
                 weights=None, device: str = "cpu", precision: str = "auto") -> RunMethod:
    """A :class:`RunMethod` for one of :data:`hybridstereo.evaluation.METHOD_NAMES`.

    ``window_us=None`` takes the method's own bin length (:data:`DEFAULT_WINDOW_US`, or the
    training window a network's weights store). ``f_mod_known`` lowers census_pattern's needed
    history to one bin (no frequency to estimate).
    """
    from ..evaluation import make_method

    names = _method_names()
    if name not in names:
        raise RunError(f"unknown method {name!r}; choose from auto, {', '.join(names)}")
    learned = name not in ("sgbm", "sgm_recon", "census", "census_pattern")
    if weights is not None and not learned:
        raise RunError(f"weights are given but method {name!r} is classical (it has none)")
    kwargs = dict(weights=weights, device=device, precision=precision) if learned else {}
    method = make_method(name, max_disp=max_disp, **kwargs)
    if window_us is None:
        window_us = DEFAULT_WINDOW_US
        if learned:
            model = name.removesuffix("_guided")
            window_us = training_window_us(model, weights) or DEFAULT_WINDOW_US
    used = max(method.num_bins * window_us, window_us + method.history_us)
    needed = max(method.num_bins * window_us, window_us)
    if method.history_us >= 500_000 and not f_mod_known:  # census_pattern and the guided networks
        needed = max(needed, PATTERN_NEEDED_US)
    network_disp = None
    if learned:
        network_disp = _weights_field(name.removesuffix("_guided"), weights, "settings", "max_disp") or 192.0
    conf = _confidence_run(name, max_disp) if name in _CLASSICAL_WITH_CONFIDENCE else None
    return RunMethod(name, method, int(window_us), int(used), int(needed), conf,
                     float(network_disp or max_disp))
