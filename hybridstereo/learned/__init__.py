"""The learned track: ActiveEventNet and ActiveEventNet+ (DESIGN §6) in PyTorch.

Models take the network's input representation (``[B, C, H, W]``, or ``[B, T, C, H, W]`` for
ActiveEventNet+) and return float disparity ``[B, H, W]`` in pixels.
"""

from ._cost_volume import COST_VOLUMES, CostVolume
from ._errors import MissingWeightsError, ModelSettingsError, WeightsError
from ._models import ActiveEventNet, ActiveEventNetPlus
from ._settings import ActiveEventNetPlusSettings, ActiveEventNetSettings

__all__ = [
    "COST_VOLUMES", "ActiveEventNet", "ActiveEventNetPlus", "ActiveEventNetPlusSettings", "ActiveEventNetSettings",
    "CostVolume", "MissingWeightsError", "ModelSettingsError", "WeightsError",
]
