"""Readers and writers of event recordings, all producing :class:`~hybridstereo.EventStream`.

:func:`open` picks the reader from the file's content (and checks that its
extension agrees). Formats, one module each:

- :mod:`hybridstereo.io.h5` — DSEC ``events.h5`` (lazy windows via ``ms_to_idx``,
  chunked writer) and MVSEC ``/davis/<camera>/events``;
- :mod:`hybridstereo.io.dataset` — the DSEC-like sequence folder of DESIGN §3;
- :mod:`hybridstereo.io.paper` — the paper's per-sample ``.npy`` dataset;
- :mod:`hybridstereo.io.aedat4` — AEDAT4 mono/stereo via dv-processing and faery;
- :mod:`hybridstereo.io.rosbag` — ROS1/ROS2 bags with ``dvs_msgs/EventArray`` via rosbags;
- :mod:`hybridstereo.io.text` — ``t x y p`` text/CSV and ``.npy``/``.npz``.

Every failure raises :class:`RecordingError` (a subclass of ``EventFormatError``).
"""

from __future__ import annotations

import importlib

from ._convert import OUTPUT_FORMATS, convert
from ._errors import RecordingError, SensorSizeWarning, StorageError
from ._open import detect_format, open
from ._recording import TRIGGER_DTYPE, Recording

_SUBMODULES = ("aedat4", "dataset", "h5", "paper", "rosbag", "text")

__all__ = ["OUTPUT_FORMATS", "TRIGGER_DTYPE", "Recording", "RecordingError", "SensorSizeWarning", "StorageError",
           "convert", "detect_format", "open", *_SUBMODULES]


def __getattr__(name: str):
    if name in _SUBMODULES:
        return importlib.import_module(f"hybridstereo.io.{name}")
    raise AttributeError(f"module 'hybridstereo.io' has no attribute {name!r}")
