"""DSEC-layout HDF5 event files (lazy windowed reader, chunked writer) and MVSEC event arrays."""

from ._h5 import COMPRESSIONS, DEFAULT_CHUNK_EVENTS, H5EventWriter, read_h5, read_h5_recording, write_h5

__all__ = ["COMPRESSIONS", "DEFAULT_CHUNK_EVENTS", "H5EventWriter", "read_h5", "read_h5_recording", "write_h5"]
