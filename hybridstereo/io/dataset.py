"""The DSEC-like sequence folder of DESIGN §3 (writer used by the simulator, reader yielding samples)."""

from ._dataset import (
    MAX_PNG_DISPARITY,
    Sequence,
    SequenceWriter,
    open_sequence,
    read_disparity_png,
    write_disparity_png,
)

__all__ = ["MAX_PNG_DISPARITY", "Sequence", "SequenceWriter", "open_sequence", "read_disparity_png",
           "write_disparity_png"]
