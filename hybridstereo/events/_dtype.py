"""The one event dtype of hybridstereo (DESIGN §2)."""

from __future__ import annotations

import numpy as np

#: Structured event dtype: x column, y row (pixels), t microseconds, p 0 = OFF / 1 = ON.
EVENT_DTYPE = np.dtype([("x", np.uint16), ("y", np.uint16), ("t", np.int64), ("p", np.uint8)])

#: DAVIS346 sensor size as (width, height) in pixels.
DAVIS346_SIZE = (346, 260)
