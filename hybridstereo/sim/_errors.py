"""Errors of the simulator area."""

from __future__ import annotations

from .._errors import ShapeError


class SimulationError(ValueError):
    """Invalid simulator settings or a request the simulator cannot honour.

    The message names the setting, the expected value and the one found.
    """


__all__ = ["ShapeError", "SimulationError"]
