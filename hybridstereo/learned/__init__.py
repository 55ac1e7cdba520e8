"""The learned track: ActiveEventNet and ActiveEventNet+ (DESIGN §6) in PyTorch.

Models take the network's input representation (``[B, C, H, W]``, or ``[B, T, C, H, W]`` for
ActiveEventNet+) and return float disparity ``[B, H, W]`` in pixels; :func:`predict` wraps them for
event streams or arrays and returns float32 NumPy. Weights are safetensors files
(:func:`save_weights`, :func:`load_weights`). Both accept classical disparity hints that modulate
the cost volume (guided stereo: :class:`GuidanceSettings`, :func:`classical_hints`).
:class:`ActiveEventNetPlusFusion` adds APS frames (events + frames, the paper's extension).
:func:`predict` runs each network in torch or ONNX Runtime, whichever is faster here (``runtime="auto"``), and
keeps the seeded network's per-bin features for the next windows that share those bins (:func:`clear_feature_cache`).
Training and its dataset caches (what ``hybridstereo train`` uses): :mod:`hybridstereo.learned.training`.
"""

from ._bin_cache import clear_feature_cache
from ._cost_volume import COST_VOLUMES, CostVolume
from ._export import export_onnx
from ._frames import MissingFramesError, newest_frames, recorded_rate_hz, subsample_frames
from ._errors import MissingWeightsError, ModelSettingsError, WeightsError
from ._fusion import MODALITIES, ActiveEventNetPlusFusion, ActiveEventNetPlusFusionSettings, CostFusion, frames_to_tensor
from ._guidance import GuidanceSettings, classical_hints, modulate_cost, pool_hints
from ._models import ActiveEventNet, ActiveEventNetPlus
from ._inference import fold_batchnorm, fuse_activations, prepare_for_inference, to_channels_last
from ._matching import SHIFTS_PX, matching_check
from ._predict import check_device, load_network, pad_for_network, predict
from ._seeded import ActiveEventNetPlusSeeded, fill_seed
from ._settings import ActiveEventNetPlusSeededSettings, ActiveEventNetPlusSettings, ActiveEventNetSettings
from ._streaming import StreamingActiveEventNetPlus, StreamingActiveEventNetPlusSeeded
from ._weights import load_weights, read_weights, save_weights, shipped_weights_path

__all__ = [
    "COST_VOLUMES", "MODALITIES", "SHIFTS_PX", "ActiveEventNet", "ActiveEventNetPlus", "ActiveEventNetPlusFusion",
    "ActiveEventNetPlusFusionSettings", "ActiveEventNetPlusSeeded", "ActiveEventNetPlusSeededSettings", "ActiveEventNetPlusSettings", "ActiveEventNetSettings", "CostFusion",
    "CostVolume", "GuidanceSettings", "MissingFramesError", "MissingWeightsError", "ModelSettingsError", "StreamingActiveEventNetPlus", "StreamingActiveEventNetPlusSeeded", "WeightsError",
    "check_device", "classical_hints", "clear_feature_cache", "export_onnx", "fill_seed", "fold_batchnorm", "frames_to_tensor", "fuse_activations", "load_network", "load_weights", "matching_check", "modulate_cost", "newest_frames", "pad_for_network", "pool_hints", "predict", "prepare_for_inference", "read_weights", "recorded_rate_hz", "save_weights", "shipped_weights_path", "subsample_frames", "to_channels_last",
]
