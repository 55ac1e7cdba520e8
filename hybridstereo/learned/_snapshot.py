"""Which state of its weights a network is in, to tell whether they changed (e.g. a training step in place).

What is derived from the weights and kept between calls (the seeded network's bin features, the exported
ONNX graph's name) is stored with the version it was derived from and reused only while
:func:`weights_version` still returns it. One copy of the weights is kept per network, and each call
compares against it: exact equality of every parameter and buffer, about 0.3 ms per million values on one core.
"""

from __future__ import annotations

import weakref

import torch

_states: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()  # network → (copy of its weights, version)


def _tensors(net: torch.nn.Module) -> list[torch.Tensor]:
    return [t.detach() for t in (*net.parameters(), *net.buffers())]


def weights_version(net: torch.nn.Module) -> int:
    """A number that changes whenever ``net``'s parameters or buffers stop equalling those it last saw."""
    current = _tensors(net)
    known = _states.get(net)
    if known is not None:
        copy, version = known
        if len(copy) == len(current) and all(a.shape == b.shape and a.dtype == b.dtype and a.device == b.device
                                             and torch.equal(a, b) for a, b in zip(current, copy)):
            return version
    version = 0 if known is None else known[1] + 1
    _states[net] = ([t.clone() for t in current], version)
    return version


__all__ = ["weights_version"]
