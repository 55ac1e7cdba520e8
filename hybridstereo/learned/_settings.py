"""Settings of the networks (frozen dataclasses, validated on construction)."""

from __future__ import annotations

from dataclasses import dataclass

from ._cost_volume import COST_VOLUMES
from ._errors import ModelSettingsError

CONV_TYPES = ("mobilenet", "standard")
TEMPORAL_CELLS = ("etc", "etc_two_gate", "convgru", "convlstm")
WINDOWS = ("causal", "centred")


def _choice(name, value, allowed):
    if value not in allowed:
        raise ModelSettingsError(f"{name} must be one of {allowed}, got {value!r}")


#: Upper bounds of the size settings: far beyond any useful network (the paper's max_disp is 192, its
#: input 3 channels, its T 3), low enough that settings read from a damaged or hostile weights file
#: cannot ask for terabytes before a single layer is built.
MAX_DISP_LIMIT = 1024
MAX_CHANNELS = 1024
MAX_BINS = 64


def _max_disp(value):
    _positive_int("max_disp", value, minimum=4, maximum=MAX_DISP_LIMIT)
    if value % 4:
        raise ModelSettingsError(f"max_disp must be a multiple of 4, got {value}")


def _positive_int(name, value, *, minimum=1, maximum=None):
    if not isinstance(value, int) or isinstance(value, bool) or value < minimum:
        raise ModelSettingsError(f"{name} must be an integer >= {minimum}, got {value!r}")
    if maximum is not None and value > maximum:
        raise ModelSettingsError(f"{name} must be at most {maximum}, got {value!r}")


@dataclass(frozen=True)
class ActiveEventNetSettings:
    """Settings of :class:`ActiveEventNet`.

    Attributes
    ----------
    max_disp : int
        Disparity range in pixels (``0 … max_disp − 1``); a multiple of 4, at most 1024. The network works on
        ``D' = max_disp / 4`` disparities at 1/4 resolution and all aggregation widths equal ``D'``.
        The paper uses 192; for the DAVIS346 rig (f·B ≈ 20 px·m) 96 covers every depth beyond 0.21 m.
    cost_volume : str
        ``"dynamic"`` (paper), ``"attention"``, ``"concat"`` or ``"correlation"`` (see ``_cost_volume``).
    reference_loop : bool
        Build the cost volume with the reference per-disparity loop (slow; for checks).
    conv : str
        ``"mobilenet"`` (paper) or ``"standard"`` dense convolutions (MobileNet ablation).
    in_channels : int
        Channels of the input representation (3 for the paper's event image, 2 for ON/OFF counts,
        the bin count for a voxel grid, ...); at most 1024.
    disparity_chunk : int
        Disparities the batched cost volume processes together (0 = all); lowers peak memory.
    """

    max_disp: int = 192
    cost_volume: str = "dynamic"
    reference_loop: bool = False
    conv: str = "mobilenet"
    in_channels: int = 3
    disparity_chunk: int = 0

    def __post_init__(self):
        _max_disp(self.max_disp)
        _choice("cost_volume", self.cost_volume, COST_VOLUMES)
        _choice("conv", self.conv, CONV_TYPES)
        if not isinstance(self.reference_loop, bool):
            raise ModelSettingsError(f"reference_loop must be a bool, got {self.reference_loop!r}")
        _positive_int("in_channels", self.in_channels, maximum=MAX_CHANNELS)
        _positive_int("disparity_chunk", self.disparity_chunk, minimum=0, maximum=MAX_DISP_LIMIT // 4)

    @property
    def num_disp(self) -> int:
        """D' = max_disp / 4, the 1/4-resolution disparity count (= the aggregation width)."""
        return self.max_disp // 4


@dataclass(frozen=True)
class ActiveEventNetPlusSettings(ActiveEventNetSettings):
    """Settings of :class:`ActiveEventNetPlus` (all of :class:`ActiveEventNetSettings` plus the temporal part).

    Attributes
    ----------
    temporal_cell : str
        ``"etc"`` (paper: one unified gate, no reset), ``"etc_two_gate"`` (public code: update and
        reset gates), ``"convgru"`` or ``"convlstm"`` (3×3 recurrent convolutions, ablation).
    num_bins : int
        T, time bins per prediction (paper: 3).
    bidirectional : bool
        Run the cell forward and backward over the bins (shared weights) and project both final states,
        as the public code does. Needs the whole window, so it suits the centred window.
    window : str
        ``"causal"``: the T bins ending at the label time, the last is the reference bin (default).
        ``"centred"``: the public code's window, the middle bin is the reference (needs future bins).
    hidden_channels : int or None
        Hidden width of the cell; None derives ``⌊0.95 · D'/2⌋`` (22 for max_disp 192, as the public code).
    temporal_residual : bool
        Add the fusion's output to the reference bin's volume (a skip around the cell, see
        :class:`~._temporal.TemporalFusion`); False is the paper's form. Networks fine-tuned from
        ActiveEventNet weights use True.
    """

    temporal_cell: str = "etc"
    num_bins: int = 3
    bidirectional: bool = False
    window: str = "causal"
    hidden_channels: int | None = None
    temporal_residual: bool = False

    def __post_init__(self):
        super().__post_init__()
        _choice("temporal_cell", self.temporal_cell, TEMPORAL_CELLS)
        _positive_int("num_bins", self.num_bins, maximum=MAX_BINS)
        _choice("window", self.window, WINDOWS)
        for name in ("bidirectional", "temporal_residual"):
            if not isinstance(getattr(self, name), bool):
                raise ModelSettingsError(f"{name} must be a bool, got {getattr(self, name)!r}")
        if self.hidden_channels is not None:
            _positive_int("hidden_channels", self.hidden_channels, maximum=MAX_CHANNELS)
        if self.hidden < 1:
            raise ModelSettingsError(f"max_disp {self.max_disp} gives a hidden width < 1; pass hidden_channels")

    @property
    def hidden(self) -> int:
        """Hidden width of the temporal cell."""
        return self.hidden_channels if self.hidden_channels is not None else int(0.95 * (self.num_disp / 2))

    @property
    def reference_bin(self) -> int:
        """Index of the bin the label belongs to: the last (causal) or the middle (centred)."""
        return self.num_bins - 1 if self.window == "causal" else self.num_bins // 2


@dataclass(frozen=True)
class ActiveEventNetPlusSeededSettings:
    """Settings of :class:`~hybridstereo.learned.ActiveEventNetPlusSeeded` (the classical-seeded network).

    Attributes
    ----------
    max_disp : int
        Full search range (px; a multiple of 4): the coarse search where no seed is near.
    in_channels : int
        Channels of the input representation (3 for the paper's event image).
    num_bins : int
        T, time bins per prediction (the last is the label's).
    temporal_cell : str
        Cell fusing the T bands (see ``_temporal``).
    band_px : int
        Half-width of the band searched around the centre (px): ``2·band_px + 1`` disparities 1 px apart.
    near_px : float
        A 1/4-resolution cell whose nearest seed is at most this far (px) is searched around the filled
        seed; farther cells around the coarse full-range estimate.
    groups : int
        Groups of the group-wise band correlation (divides ``feature_channels``).
    feature_channels : int
    hidden_channels : int
        Width of the temporal cell.
    refine_width : int
        Channels of the full-resolution refinement U-Net (its 1/2 and 1/4 levels have twice as many): most of
        the network's work at 346×260 (7.4 of 11.7 GMAC at 32).
    """

    max_disp: int = 96
    in_channels: int = 3
    num_bins: int = 3
    temporal_cell: str = "etc"
    band_px: int = 4
    near_px: float = 8.0
    groups: int = 4
    feature_channels: int = 32
    hidden_channels: int = 24
    refine_width: int = 32

    def __post_init__(self):
        _max_disp(self.max_disp)
        _positive_int("in_channels", self.in_channels, maximum=MAX_CHANNELS)
        _positive_int("num_bins", self.num_bins, maximum=MAX_BINS)
        _choice("temporal_cell", self.temporal_cell, TEMPORAL_CELLS)
        _positive_int("band_px", self.band_px, maximum=64)
        if not (isinstance(self.near_px, (int, float)) and 0 <= self.near_px <= MAX_DISP_LIMIT):
            raise ModelSettingsError(f"near_px must be a number in [0, {MAX_DISP_LIMIT}], got {self.near_px!r}")
        _positive_int("groups", self.groups, maximum=MAX_CHANNELS)
        _positive_int("feature_channels", self.feature_channels, maximum=MAX_CHANNELS)
        if self.feature_channels % self.groups:
            raise ModelSettingsError(f"groups ({self.groups}) must divide feature_channels ({self.feature_channels})")
        _positive_int("hidden_channels", self.hidden_channels, maximum=MAX_CHANNELS)
        _positive_int("refine_width", self.refine_width, maximum=MAX_CHANNELS)

    @property
    def num_disp(self) -> int:
        """max_disp / 4, the planes of the coarse 1/4-resolution search."""
        return self.max_disp // 4

    @property
    def hidden(self) -> int:
        return self.hidden_channels
