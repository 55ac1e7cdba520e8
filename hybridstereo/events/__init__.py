"""Event container, dtype and filters (DESIGN §2)."""

from .._errors import EventFormatError
from ._dtype import DAVIS346_SIZE, EVENT_DTYPE
from ._stream import EventStream

__all__ = ["DAVIS346_SIZE", "EVENT_DTYPE", "EventFormatError", "EventStream"]
