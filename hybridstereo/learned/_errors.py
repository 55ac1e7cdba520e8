"""Typed errors of the learned track."""

from __future__ import annotations


class ModelSettingsError(ValueError):
    """A network or training setting outside its allowed values (the message names it)."""


class WeightsError(ValueError):
    """A weights file that is corrupted, not safetensors, or does not match the model it is loaded into."""


class MissingWeightsError(FileNotFoundError):
    """No weights file where one was expected (the message says how to train or pass one)."""
