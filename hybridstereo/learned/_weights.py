"""Weights as safetensors files (no pickle: loading never executes code).

A file holds the state dict plus metadata: ``format = "hybridstereo"``, the model class and its
settings as JSON, so :func:`load_weights` can rebuild the model or check that it matches.
"""

from __future__ import annotations

import json
from dataclasses import asdict
from pathlib import Path

import torch

from .._atomic import atomic_output
from ._errors import MissingWeightsError, WeightsError
from ._fusion import ActiveEventNetPlusFusion, ActiveEventNetPlusFusionSettings
from ._models import ActiveEventNet, ActiveEventNetPlus
from ._seeded import ActiveEventNetPlusSeeded
from ._settings import ActiveEventNetPlusSeededSettings, ActiveEventNetPlusSettings, ActiveEventNetSettings

MODELS = {"activeeventnet": ActiveEventNet, "activeeventnet_plus": ActiveEventNetPlus,
          "activeeventnet_plus_fusion": ActiveEventNetPlusFusion, "activeeventnet_plus_seeded": ActiveEventNetPlusSeeded}
_SETTINGS = {ActiveEventNet: ActiveEventNetSettings, ActiveEventNetPlus: ActiveEventNetPlusSettings,
             ActiveEventNetPlusFusion: ActiveEventNetPlusFusionSettings,
             ActiveEventNetPlusSeeded: ActiveEventNetPlusSeededSettings}
_CLASS_TO_NAME = {cls: name for name, cls in MODELS.items()}
WEIGHTS_DIR = Path(__file__).resolve().parent.parent / "weights"


def shipped_weights_path(model: str) -> Path:
    """Path of the shipped weights of ``model`` (``hybridstereo/weights/<model>.safetensors``)."""
    return WEIGHTS_DIR / f"{model}.safetensors"


def save_weights(model: torch.nn.Module, path, *, metadata: dict[str, str] | None = None) -> Path:
    """Write ``model``'s state dict and settings to a safetensors file; returns the path."""
    from safetensors import SafetensorError
    from safetensors.torch import save_file

    if type(model) not in _CLASS_TO_NAME:
        raise WeightsError(f"model: expected one of {[c.__name__ for c in MODELS.values()]}, got {type(model).__name__}")
    meta = {"format": "hybridstereo", "model": _CLASS_TO_NAME[type(model)],
            "settings": json.dumps(asdict(model.settings))}
    meta.update({str(k): str(v) for k, v in (metadata or {}).items()})
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    state = {k: v.detach().contiguous().cpu() for k, v in model.state_dict().items()}
    try:
        with atomic_output(path, overwrite=True) as tmp:  # an interrupted save never leaves a truncated file
            save_file(state, str(tmp), metadata=meta)
    except SafetensorError as exc:  # safetensors reports I/O failures (a full disk) as its own error
        raise OSError(f"{path}: cannot write the weights ({exc}); nothing was written") from exc
    return path


def read_weights(path) -> tuple[dict[str, torch.Tensor], dict[str, str]]:
    """Tensors and metadata of a weights file, with typed errors for missing or corrupted files."""
    from safetensors import SafetensorError
    from safetensors.torch import load_file, safe_open

    path = Path(path)
    if not path.is_file():
        raise MissingWeightsError(f"weights file {path} does not exist")
    try:
        with safe_open(str(path), framework="pt") as f:
            meta = dict(f.metadata() or {})
        tensors = load_file(str(path))
    except (SafetensorError, OSError, ValueError) as exc:
        raise WeightsError(f"{path}: not a readable safetensors weights file ({exc})") from exc
    if meta.get("format") != "hybridstereo" or meta.get("model") not in MODELS or "settings" not in meta:
        raise WeightsError(f"{path}: metadata lacks format='hybridstereo', a known 'model' and 'settings'; "
                           "write weights with hybridstereo.learned.save_weights")
    return tensors, meta


def load_weights(path, model: torch.nn.Module | None = None) -> torch.nn.Module:
    """Load a weights file into ``model`` (checked to match), or build the model the file describes.

    Raises
    ------
    MissingWeightsError
        The file does not exist.
    WeightsError
        Not a safetensors file, corrupted, or keys/shapes/settings that do not match ``model``.
    """
    tensors, meta = read_weights(path)
    cls = MODELS[meta["model"]]
    if model is None:
        try:
            model = cls(_SETTINGS[cls](**json.loads(meta["settings"])))
        except (TypeError, ValueError) as exc:
            raise WeightsError(f"{path}: settings in the metadata are not valid for {cls.__name__} ({exc})") from exc
    elif type(model) is not cls:
        raise WeightsError(f"{path}: holds {cls.__name__} weights, the model is a {type(model).__name__}")
    expected = model.state_dict()
    missing = sorted(set(expected) - set(tensors))
    unexpected = sorted(set(tensors) - set(expected))
    wrong = sorted(k for k in set(expected) & set(tensors) if expected[k].shape != tensors[k].shape)
    if missing or unexpected or wrong:
        details = []
        if missing:
            details.append(f"missing {len(missing)} (e.g. {missing[:3]})")
        if unexpected:
            details.append(f"unexpected {len(unexpected)} (e.g. {unexpected[:3]})")
        if wrong:
            k = wrong[0]
            details.append(f"{len(wrong)} with other shapes (e.g. {k}: file {tuple(tensors[k].shape)}, "
                           f"model {tuple(expected[k].shape)})")
        raise WeightsError(f"{path}: does not match the model ({'; '.join(details)}); file settings "
                           f"{meta['settings']}, model settings {json.dumps(asdict(model.settings))}")
    model.load_state_dict(tensors)
    return model


def transfer_weights(path, model: torch.nn.Module) -> list[str]:
    """Copy into ``model`` every tensor of a weights file whose name and shape match; returns the names left
    as they were (e.g. ActiveEventNet+ started from ActiveEventNet: all but the temporal cell transfer).

    A model with an ``adapt_weights(tensors)`` method first adapts the file's tensors to itself (the seeded
    network narrows a wider refinement: :func:`._narrow.narrow_refinement`). Raises :class:`WeightsError`
    when nothing matches (a file of an unrelated network).
    """
    tensors, meta = read_weights(path)
    if hasattr(model, "adapt_weights"):
        tensors = model.adapt_weights(tensors)
    state = model.state_dict()
    shared = {k: v for k, v in tensors.items() if k in state and state[k].shape == v.shape}
    if not shared:
        raise WeightsError(f"{path}: no tensor of its {meta['model']} weights matches {type(model).__name__}")
    model.load_state_dict({**state, **shared})
    return sorted(set(state) - set(shared))
