"""The error type of the geometry area."""

from __future__ import annotations

from .._errors import ShapeError


class CalibrationError(ShapeError):
    """A calibration value, matrix or file that does not fit what geometry expects.

    Raised for matrices of the wrong shape, non-finite or non-positive intrinsics,
    unknown distortion models, and calibration files with missing or malformed
    fields (the message names the file and the field).
    """
