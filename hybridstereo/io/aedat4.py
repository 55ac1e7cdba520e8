"""AEDAT4 (iniVation DV) mono and stereo recordings: events, APS frames, triggers."""

from ._aedat4 import DEFAULT_PACKET_EVENTS, TRIGGER_TYPES, Aedat4Writer, inspect_aedat4, read_aedat4, write_aedat4
from ._recording import TRIGGER_DTYPE

__all__ = ["DEFAULT_PACKET_EVENTS", "TRIGGER_DTYPE", "TRIGGER_TYPES", "Aedat4Writer", "inspect_aedat4",
           "read_aedat4", "write_aedat4"]
