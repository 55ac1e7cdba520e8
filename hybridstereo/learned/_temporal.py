"""Temporal fusion of ActiveEventNet+ (DESIGN §6): a per-pixel recurrent cell over T cost volumes.

Each cell maps an input ``x`` ``[B, C, h, w]`` and its state to a new state; ``hidden(state)`` is the
``[B, H', h, w]`` hidden map. :class:`TemporalFusion` runs a cell over the bins from a zero state
(optionally both ways) and projects the final hidden state(s) back to ``C`` channels with a 1×1 conv;
with ``residual=True`` the projection is added to the reference bin's input (a skip around the cell).
"""

from __future__ import annotations

import torch
from torch import nn


class _HiddenOnlyCell(nn.Module):
    """Base of the cells whose state is the hidden map alone."""

    def __init__(self, hidden: int):
        super().__init__()
        self.hidden_channels = hidden

    def initial_state(self, x):
        return (x.new_zeros((x.shape[0], self.hidden_channels, *x.shape[2:])),)

    @staticmethod
    def hidden(state):
        return state[0]


class ETCCell(_HiddenOnlyCell):
    """The paper's ETC cell: ``g = σ(W_g[x, h])``, ``h̃ = ReLU(W_c[x, h])``, ``h ← (1−g)⊙h + g⊙h̃`` (1×1 convs)."""

    def __init__(self, in_ch: int, hidden: int):
        super().__init__(hidden)
        self.gate = nn.Conv2d(in_ch + hidden, hidden, 1)
        self.candidate = nn.Conv2d(in_ch + hidden, hidden, 1)

    def forward(self, x, state):
        (h,) = state
        xh = torch.cat((x, h), dim=1)
        g = torch.sigmoid(self.gate(xh))
        return ((1 - g) * h + g * torch.relu(self.candidate(xh)),)


class ETCTwoGateCell(_HiddenOnlyCell):
    """The public code's form: update ``z`` and reset ``r`` gates, ``h̃ = ReLU(W_c[x, r⊙h])`` (1×1 convs)."""

    def __init__(self, in_ch: int, hidden: int):
        super().__init__(hidden)
        self.gate = nn.Conv2d(in_ch + hidden, hidden, 1)
        self.reset = nn.Conv2d(in_ch + hidden, hidden, 1)
        self.candidate = nn.Conv2d(in_ch + hidden, hidden, 1)

    def forward(self, x, state):
        (h,) = state
        xh = torch.cat((x, h), dim=1)
        z = torch.sigmoid(self.gate(xh))
        r = torch.sigmoid(self.reset(xh))
        cand = torch.relu(self.candidate(torch.cat((x, r * h), dim=1)))
        return ((1 - z) * h + z * cand,)


class ConvGRUCell(_HiddenOnlyCell):
    """Convolutional GRU with 3×3 convolutions and a tanh candidate (ablation)."""

    def __init__(self, in_ch: int, hidden: int):
        super().__init__(hidden)
        self.gate = nn.Conv2d(in_ch + hidden, hidden, 3, padding=1)
        self.reset = nn.Conv2d(in_ch + hidden, hidden, 3, padding=1)
        self.candidate = nn.Conv2d(in_ch + hidden, hidden, 3, padding=1)

    def forward(self, x, state):
        (h,) = state
        xh = torch.cat((x, h), dim=1)
        z = torch.sigmoid(self.gate(xh))
        r = torch.sigmoid(self.reset(xh))
        cand = torch.tanh(self.candidate(torch.cat((x, r * h), dim=1)))
        return ((1 - z) * h + z * cand,)


class ConvLSTMCell(nn.Module):
    """Convolutional LSTM with one 3×3 convolution giving the input, forget, output and cell gates (ablation)."""

    def __init__(self, in_ch: int, hidden: int):
        super().__init__()
        self.hidden_channels = hidden
        self.gates = nn.Conv2d(in_ch + hidden, 4 * hidden, 3, padding=1)

    def initial_state(self, x):
        zeros = x.new_zeros((x.shape[0], self.hidden_channels, *x.shape[2:]))
        return zeros, zeros

    def forward(self, x, state):
        h, c = state
        i, f, o, g = torch.chunk(self.gates(torch.cat((x, h), dim=1)), 4, dim=1)
        c = torch.sigmoid(f) * c + torch.sigmoid(i) * torch.tanh(g)
        return torch.sigmoid(o) * torch.tanh(c), c

    @staticmethod
    def hidden(state):
        return state[0]


CELLS = {"etc": ETCCell, "etc_two_gate": ETCTwoGateCell, "convgru": ConvGRUCell, "convlstm": ConvLSTMCell}


class TemporalFusion(nn.Module):
    """Fuse a sequence ``[B, T, C, h, w]`` into ``[B, C, h, w]`` (zero initial state, 1×1 output projection).

    With ``bidirectional=True`` the same cell also runs from the last bin to the first and the two
    final hidden states are concatenated before the projection (the public code's form).
    With ``residual=True`` the output is ``sequence[:, reference] + project(h)``: the cell adds what the
    other bins tell about the reference bin. The paper's form (False) passes the reference bin through
    the ``hidden``-channel state only (11 channels for 24 disparity planes at max_disp 96), so weights
    of a single-bin network cannot start it; with the skip and a zero projection
    (:func:`~._init.identity_init`) ActiveEventNet+ starts as the ActiveEventNet it is fine-tuned from.
    """

    def __init__(self, channels: int, hidden: int, *, cell: str = "etc", bidirectional: bool = False,
                 residual: bool = False):
        super().__init__()
        self.cell = CELLS[cell](channels, hidden)
        self.bidirectional = bidirectional
        self.residual = residual
        self.project = nn.Conv2d(hidden * (2 if bidirectional else 1), channels, 1)

    def _run(self, bins):
        state = self.cell.initial_state(bins[0])
        for x in bins:
            state = self.cell(x, state)
        return self.cell.hidden(state)

    def forward(self, sequence: torch.Tensor, reference: int = -1) -> torch.Tensor:
        """``[B, T, C, h, w]`` → ``[B, C, h, w]``; ``reference``: index of the bin the skip carries (residual only)."""
        bins = sequence.unbind(dim=1)
        h = self._run(bins)
        if self.bidirectional:
            h = torch.cat((h, self._run(bins[::-1])), dim=1)
        out = self.project(h)
        return out + bins[reference] if self.residual else out
