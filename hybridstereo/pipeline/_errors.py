"""Errors of ``hybridstereo run``: bad settings, inputs that do not fit together, live sources that fail."""

from __future__ import annotations


class RunError(ValueError):
    """A run cannot start or go on: a setting out of range, cameras or calibration that do not fit.

    The message names the argument or file, what was expected and what is there.
    """


class LiveSourceError(RunError):
    """A live source (``tcp://HOST:PORT``) cannot be reached or sends no events."""
