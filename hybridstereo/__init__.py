"""hybridstereo: active event-based stereo (DAVIS346 pair + modulated IR dot projector).

Shared layer: :class:`EventStream`, representations, geometry, metrics, viz, io.
Classical track: :func:`sgm`, :func:`census_sgm`. Learned track: :mod:`hybridstereo.learned`.
Simulator: :mod:`hybridstereo.sim`. Depth from a recording or live stream: :func:`run`
(:mod:`hybridstereo.pipeline`). Heavy areas (torch, OpenCV) import on first use.
"""

from __future__ import annotations

import importlib

from ._cpu import CpuInfo, UnsupportedPrecisionError, cpu_info, resolve_precision
from ._errors import EventFormatError, ShapeError
from .events import DAVIS346_SIZE, EVENT_DTYPE, EventStream

__version__ = "0.1.0"

_SUBMODULES = (
    "events", "representations", "geometry", "metrics", "viz", "io", "sim", "classical", "learned",
    "synthetic", "pipeline",
)
# public function -> module that defines it (imported lazily: OpenCV/Numba/torch are slow to load)
_LAZY_FUNCTIONS = {
    "sgm": "hybridstereo.classical",
    "census_sgm": "hybridstereo.classical",
    "SGBMMatcher": "hybridstereo.classical",
    "CensusMatcher": "hybridstereo.classical",
    "run": "hybridstereo.pipeline",
    "DepthPipeline": "hybridstereo.pipeline",
}

__all__ = ["DAVIS346_SIZE", "EVENT_DTYPE", "CpuInfo", "EventFormatError", "EventStream", "ShapeError",
           "UnsupportedPrecisionError", "__version__", "cpu_info", "resolve_precision",
           *_SUBMODULES, *_LAZY_FUNCTIONS]


def __getattr__(name: str):
    if name in _SUBMODULES:
        return importlib.import_module(f"hybridstereo.{name}")
    if name in _LAZY_FUNCTIONS:
        return getattr(importlib.import_module(_LAZY_FUNCTIONS[name]), name)
    raise AttributeError(f"module 'hybridstereo' has no attribute {name!r}")
