"""ONNX export of ActiveEventNet / ActiveEventNet+ (opset 17, static input size).

The exported graph uses only ops ONNX Runtime implements on CPU: the batched cost volume (2-D
convolutions, padding, stacking), 4-D bilinear resize plus a matrix product for the trilinear
upsampling of the cost volume (no 5-D resize, no ``grid_sample``), softmax and a weighted sum.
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


class _LastStage(nn.Module):
    """Tensor-only forward of the last stage, without Python-side input checks (checked before export)."""

    def __init__(self, net):
        super().__init__()
        self.net = net

    def forward(self, left, right):
        net = self.net
        size = left.shape[-2:]
        if isinstance(net, ActiveEventNet):
            return net.heads.stage(3, net._last_costs(left, right)[0], size)[0]
        b, t = left.shape[:2]
        _, hg1 = net.encode_bins(left.flatten(0, 1), right.flatten(0, 1))
        return net.decode(hg1.unflatten(0, (b, t)), size)


def export_onnx(model: nn.Module, path, *, height: int = 272, width: int = 352, batch: int = 1,
                opset: int = 17) -> Path:
    """Export the last-stage disparity of ``model`` to an ONNX file.

    Parameters
    ----------
    model : ActiveEventNet or ActiveEventNetPlus
        Exported in eval mode with the batched cost volume (a ``reference_loop`` model is exported
        with the same weights through the batched form, which computes the same thing).
    path : str or Path
    height, width : int
        Input size, multiples of 16 (pad with :func:`pad_for_network`); the graph has static shapes.
    batch : int
    opset : int

    Returns
    -------
    path : Path
        Inputs ``left``, ``right`` (``[batch, C, H, W]``, or ``[batch, T, C, H, W]`` with
        T = ``num_bins``), output ``disparity`` ``[batch, H, W]`` float32.
    """
    if not isinstance(model, (ActiveEventNet, ActiveEventNetPlus)):
        raise ModelSettingsError(f"model must be an ActiveEventNet or ActiveEventNetPlus, got {type(model).__name__}")
    s = model.settings
    if s.reference_loop:
        batched = type(model)(replace(s, reference_loop=False))
        batched.load_state_dict(model.state_dict())
        model = batched
    shape = (batch, s.in_channels, height, width)
    if isinstance(model, ActiveEventNetPlus):
        shape = (batch, s.num_bins, s.in_channels, height, width)
    example = (torch.zeros(shape), torch.zeros(shape))
    try:
        _check_pair(*example, s, temporal=isinstance(model, ActiveEventNetPlus))
    except ShapeError as exc:
        raise ShapeError(f"height/width: {exc}") from exc
    was_training = model.training
    wrapper = _LastStage(model.cpu()).eval()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    try:
        with warnings.catch_warnings():
            # The TorchScript exporter (the dynamo one needs onnxscript, not a dependency) and its helpers
            # announce their own deprecation; scoped to this call, and the graph is checked by the parity test.
            warnings.filterwarnings("ignore", category=DeprecationWarning)
            torch.onnx.export(wrapper, example, str(path), dynamo=False, opset_version=opset,
                              input_names=["left", "right"], output_names=["disparity"])
    finally:
        model.train(was_training)
    return path
