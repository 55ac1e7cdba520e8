"""The one event dtype of hybridstereo (DESIGN §2) and the layouts it replaces.

Sizes follow one rule everywhere: a name ending in ``size`` is ``(width, height)`` (OpenCV's
``Size``, tonic's ``sensor_size``, dv-processing's ``cv::Size``); a name ``shape`` is the NumPy
array shape ``(height, width)``.
"""

from __future__ import annotations

import numpy as np

#: Structured event dtype: t microseconds (int64), x column and y row (uint16 pixels), p 0 = OFF / 1 = ON
#: (uint8). A 16-byte aligned record with dv-processing's ``EventStore.numpy()`` offsets
#: (t @ 0, x @ 8, y @ 10, p @ 12, 3 bytes of padding), so every field view is aligned and strided by
#: a multiple of its item size: ``torch.from_numpy(stream.t)`` and friends take it without a copy.
EVENT_DTYPE = np.dtype(
    {"names": ["t", "x", "y", "p"], "formats": ["<i8", "<u2", "<u2", "u1"], "offsets": [0, 8, 10, 12],
     "itemsize": 16},
    align=True,
)

#: The packed 13-byte record of hybridstereo ≤ 0.1 (x, y, t, p without padding). Arrays and ``.npy``
#: files in it are still read (:meth:`EventStream.from_structured` converts them); nothing writes it.
PACKED_EVENT_DTYPE = np.dtype([("x", "<u2"), ("y", "<u2"), ("t", "<i8"), ("p", "u1")])

#: DAVIS346 sensor size as (width, height) in pixels.
DAVIS346_SIZE = (346, 260)

#: Field names of other libraries' event arrays → our field. dv-processing's ``EventStore.numpy()``:
#: ``timestamp, x, y, polarity``; faery: ``t, x, y, on`` (``on`` titled ``p``); tonic: ``x, y, t, p``
#: (any order); DSEC / text headers: ``ts``, ``pol`` …. Names are matched case-insensitively.
FIELD_ALIASES = {
    "x": "x", "y": "y",
    "t": "t", "ts": "t", "timestamp": "t", "timestamps": "t", "time": "t",
    "p": "p", "pol": "p", "polarity": "p", "polarities": "p", "on": "p",
}
