"""A copy of a network's weights, to tell whether they changed since (e.g. a training step in place).

What is derived from the weights and kept between calls (the seeded network's bin features, the exported
ONNX graph's name) is checked against such a copy before it is reused: exact equality of every parameter
and buffer, about 0.3 ms per million values on one core.
"""

from __future__ import annotations

import torch


def weights_snapshot(net: torch.nn.Module) -> list[torch.Tensor]:
    """Copies of every parameter and buffer of ``net``, in module order."""
    return [t.detach().clone() for t in (*net.parameters(), *net.buffers())]


def same_weights(net: torch.nn.Module, snapshot: list[torch.Tensor] | None) -> bool:
    """Whether ``net``'s parameters and buffers equal ``snapshot`` exactly (False for None)."""
    if snapshot is None:
        return False
    current = [t.detach() for t in (*net.parameters(), *net.buffers())]
    return len(current) == len(snapshot) and all(
        a.shape == b.shape and a.dtype == b.dtype and a.device == b.device and torch.equal(a, b)
        for a, b in zip(current, snapshot))


__all__ = ["same_weights", "weights_snapshot"]
