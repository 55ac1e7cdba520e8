"""Typed errors and warnings of the readers and writers."""

from __future__ import annotations

from .._errors import EventFormatError


class RecordingError(EventFormatError):
    """A recording that cannot be read or written.

    Raised for unknown formats, truncated or corrupted files, missing datasets,
    camera names that do not exist, and events that break DESIGN §2 (coordinates
    outside the sensor, decreasing timestamps). The message names the file and the
    problem. Subclasses :class:`~hybridstereo.EventFormatError` (a ``ValueError``).
    """


class StorageError(RecordingError, OSError):
    """Writing a recording failed on the storage: a full disk, a read-only or missing folder.

    The partial output was removed. Both a :class:`RecordingError` and an ``OSError``.
    """


class SensorSizeWarning(UserWarning):
    """The sensor size was not stored anywhere and was guessed as max coordinate + 1."""


def where(path) -> str:
    """``"<path>: "`` prefix for messages."""
    return f"{path}: " if path is not None else ""
