"""Event container, dtype and filters (DESIGN §2)."""

from .._errors import EventFormatError
from ._buffer import EventBuffer
from ._dtype import DAVIS346_SIZE, EVENT_DTYPE
from ._noise import background_activity_filter, detect_hot_pixels, hot_pixel_filter, refractory_filter
from ._stream import EventStream

__all__ = [
    "DAVIS346_SIZE",
    "EVENT_DTYPE",
    "EventBuffer",
    "EventFormatError",
    "EventStream",
    "background_activity_filter",
    "detect_hot_pixels",
    "hot_pixel_filter",
    "refractory_filter",
]
