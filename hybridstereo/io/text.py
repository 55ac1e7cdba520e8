"""``t x y p`` text/CSV files and ``.npy``/``.npz`` event arrays."""

from ._text import FileRecording, read_npy_recording, read_text_recording, write_npz, write_text

__all__ = ["FileRecording", "read_npy_recording", "read_text_recording", "write_npz", "write_text"]
