"""Event container, dtype and filters (DESIGN §2).

Sizes: a name ending in ``size`` is ``(width, height)``; ``shape`` is ``(height, width)``.
"""

from .._errors import EventFormatError
from ._buffer import EventBuffer
from ._dtype import DAVIS346_SIZE, EVENT_DTYPE, FIELD_ALIASES, PACKED_EVENT_DTYPE
from ._noise import background_activity_filter, detect_hot_pixels, hot_pixel_filter, refractory_filter
from ._stream import EventStream, structured_fields

__all__ = [
    "DAVIS346_SIZE",
    "EVENT_DTYPE",
    "EventBuffer",
    "EventFormatError",
    "EventStream",
    "FIELD_ALIASES",
    "PACKED_EVENT_DTYPE",
    "background_activity_filter",
    "detect_hot_pixels",
    "hot_pixel_filter",
    "refractory_filter",
    "structured_fields",
]
