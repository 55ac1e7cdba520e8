"""ONNX export of ActiveEventNet / ActiveEventNet+ / the classical-seeded network (opset 17, static input size).

The exported graph uses only ops ONNX Runtime implements on CPU: the batched cost volume (2-D
convolutions, padding, stacking), 4-D bilinear resize plus a matrix product for the trilinear
upsampling of the cost volume (no 5-D resize), softmax and a weighted sum; the seeded network's band
adds a 4-D ``GridSample``. Its hole filling (SciPy's distance transform) stays outside the graph: the
filled seed and the distance to it are inputs (:func:`~hybridstereo.learned.fill_seed`). The seeded
network also exports in two parts (``part=``): the features of one bin pair, and everything after them,
so a runtime can keep each bin's features for the later windows that share the bin (as torch does).
"""

from __future__ import annotations

import warnings
from dataclasses import replace
from pathlib import Path

import torch
from torch import nn

from .._errors import ShapeError
from ._errors import ModelSettingsError
from ._models import ActiveEventNet, ActiveEventNetPlus, _check_pair
from ._seeded import ActiveEventNetPlusSeeded

#: Graph inputs and outputs per network class.
GRAPH_INPUTS = {ActiveEventNet: ("left", "right"), ActiveEventNetPlus: ("left", "right"),
                ActiveEventNetPlusSeeded: ("left", "right", "seed", "seed_confidence", "filled", "distance")}
GRAPH_OUTPUTS = {ActiveEventNet: ("disparity", "confidence"), ActiveEventNetPlus: ("disparity",),
                 ActiveEventNetPlusSeeded: ("disparity", "confidence")}
#: The seeded network's two parts (``export_onnx(part=...)``): inputs and outputs of each.
SEEDED_PARTS = {"features": (("left", "right"), ("features_left", "features_right")),
                "decode": (("features_left", "features_right", "reference", "seed", "seed_confidence", "filled",
                            "distance"), ("disparity", "confidence"))}


class _LastStage(nn.Module):
    """Tensor-only forward of the last stage, without Python-side input checks (checked before export)."""

    def __init__(self, net):
        super().__init__()
        self.net = net

    def forward(self, left, right, *seed_inputs):
        net = self.net
        size = left.shape[-2:]
        if isinstance(net, ActiveEventNet):
            return net.heads.stage(3, net._last_costs(left, right)[0], size)
        b, t = left.shape[:2]
        if isinstance(net, ActiveEventNetPlusSeeded):
            seed, seed_confidence, filled, distance = seed_inputs
            fl, fr = net.features(torch.cat((left.flatten(0, 1), right.flatten(0, 1)))).unflatten(0, (2 * b, t)).chunk(2)
            return net.decode(fl, fr, left[:, -1], seed, seed_confidence, fill=(filled, distance))
        _, hg1 = net.encode_bins(left.flatten(0, 1), right.flatten(0, 1))
        return net.decode(hg1.unflatten(0, (b, t)), size)


class _SeededFeatures(nn.Module):
    """The seeded network's features of one bin pair ``[B, C, H, W]``: ``[B, 32, H/4, W/4]`` each."""

    def __init__(self, net):
        super().__init__()
        self.net = net

    def forward(self, left, right):
        return self.net.encode_bin(left, right)


class _SeededDecode(nn.Module):
    """The seeded network after its features (:meth:`ActiveEventNetPlusSeeded.decode`), the hole filling given."""

    def __init__(self, net):
        super().__init__()
        self.net = net

    def forward(self, features_left, features_right, reference, seed, seed_confidence, filled, distance):
        return self.net.decode(features_left, features_right, reference, seed, seed_confidence, fill=(filled, distance))


def export_onnx(model: nn.Module, path, *, height: int = 272, width: int = 352, batch: int = 1,
                opset: int = 17, part: str = "all") -> Path:
    """Export the last-stage disparity of ``model`` to an ONNX file.

    Parameters
    ----------
    model : ActiveEventNet, ActiveEventNetPlus or ActiveEventNetPlusSeeded
        Exported in eval mode with the batched cost volume (a ``reference_loop`` model is exported
        with the same weights through the batched form, which computes the same thing).
    path : str or Path
    height, width : int
        Input size, multiples of 16 (pad with :func:`pad_for_network`); the graph has static shapes.
    batch : int
    opset : int
    part : {"all", "features", "decode"}
        The seeded network only: the whole network (``"all"``), the features of one bin pair (inputs
        ``left``, ``right`` ``[batch, C, H, W]``; outputs ``features_left``, ``features_right``
        ``[batch, 32, H/4, W/4]``), or everything after them (inputs ``features_left``,
        ``features_right`` ``[batch, T, 32, H/4, W/4]``, ``reference`` — the newest left bin ``[batch, C, H, W]``
        — and the four seed maps; outputs as the whole network's).

    Returns
    -------
    path : Path
        Inputs ``left``, ``right`` (``[batch, C, H, W]``, or ``[batch, T, C, H, W]`` with
        T = ``num_bins``); the seeded network also takes ``seed``, ``seed_confidence`` (0 where there
        is no seed), ``filled`` and ``distance`` (:func:`fill_seed`), all ``[batch, H, W]``. Outputs
        ``disparity`` ``[batch, H, W]`` float32 (px), and ``confidence`` (same shape) for ActiveEventNet
        (the peak probability) and the seeded network.
    """
    kind = next((k for k in GRAPH_INPUTS if type(model) is k), None)
    if kind is None:
        raise ModelSettingsError("model must be an ActiveEventNet, ActiveEventNetPlus or ActiveEventNetPlusSeeded, "
                                 f"got {type(model).__name__}")
    if part not in ("all", *SEEDED_PARTS):
        raise ModelSettingsError(f"part must be 'all', 'features' or 'decode', got {part!r}")
    if part != "all" and kind is not ActiveEventNetPlusSeeded:
        raise ModelSettingsError(f"part={part!r}: only the seeded network exports in parts, not {kind.__name__}")
    s = model.settings
    if getattr(s, "reference_loop", False):
        batched = type(model)(replace(s, reference_loop=False))
        batched.load_state_dict(model.state_dict())
        model = batched
    shape = (batch, s.in_channels, height, width)
    if kind is not ActiveEventNet:
        shape = (batch, s.num_bins, s.in_channels, height, width)
    example = (torch.zeros(shape), torch.zeros(shape))
    try:
        if kind is ActiveEventNetPlusSeeded:
            maps = torch.zeros((batch, height, width))
            model._check(*example, maps, maps)
            example += (maps, maps, maps, maps)
        else:
            _check_pair(*example, s, temporal=kind is ActiveEventNetPlus)
    except ShapeError as exc:
        raise ShapeError(f"height/width: {exc}") from exc
    was_training = model.training
    wrapper = {"all": _LastStage, "features": _SeededFeatures, "decode": _SeededDecode}[part](model.cpu()).eval()
    names = SEEDED_PARTS[part] if part != "all" else (GRAPH_INPUTS[kind], GRAPH_OUTPUTS[kind])
    if part != "all":
        one_bin = example[0][:, -1]
        if part == "features":
            example = (one_bin, one_bin)
        else:
            with torch.no_grad():
                feats = model.encode_bin(one_bin, one_bin)[0]
            feats = feats[:, None].expand(-1, s.num_bins, -1, -1, -1).contiguous()
            example = (feats, feats, one_bin) + example[2:]
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    try:
        with warnings.catch_warnings():
            # The TorchScript exporter (the dynamo one needs onnxscript, not a dependency) and its helpers
            # announce their own deprecation; scoped to this call, and the graph is checked by the parity test.
            warnings.filterwarnings("ignore", category=DeprecationWarning)
            # shapes read as Python numbers are traced as constants: intended, the graph's size is static
            warnings.filterwarnings("ignore", category=torch.jit.TracerWarning)
            torch.onnx.export(wrapper, example, str(path), dynamo=False, opset_version=opset,
                              input_names=list(names[0]), output_names=list(names[1]))
    finally:
        model.train(was_training)
    return path
