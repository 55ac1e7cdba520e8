"""Inference-only rewrites of a network: folded BatchNorm, fused convolution + activation, channels-last;
and the channel concatenation the networks use so that a channels-last network stays fast (:func:`cat_channels`).

Each keeps the outputs up to float rounding and changes the module tree or the state dict, so apply
them to a network after loading its weights (``predict`` and ``hybridstereo eval`` do so for the
networks they load themselves), never to one you will train or save.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch.nn.utils.fusion import fuse_conv_bn_eval

from ._errors import ModelSettingsError


def cat_channels(tensors) -> torch.Tensor:
    """``torch.cat(tensors, dim=1)`` of ``[N, C_i, H, W]`` tensors, fast for channels-last ones.

    torch's channel concatenation of channels-last tensors takes a slow path: 38 ms for 64 + 32 channels at
    352×272 on one AMD EPYC Zen 3 thread, 4.8 ms when the same memory is joined along its last axis (the
    permuted NHWC view), which this does when every input is channels-last. Same values, channels-last result.
    """
    if all(t.ndim == 4 and t.is_contiguous(memory_format=torch.channels_last) and not t.is_contiguous()
           for t in tensors):
        return torch.cat([t.permute(0, 2, 3, 1) for t in tensors], dim=-1).permute(0, 3, 1, 2)
    return torch.cat(tensors, dim=1)


def to_channels_last(model: torch.nn.Module) -> torch.nn.Module:
    """Store the 4-D convolution weights of ``model`` channels-last, in place (Conv3d weights stay as they are),
    and have its feature extractors (modules with a ``channels_last_input`` flag) turn their input to that layout.

    Weights alone are not enough: a contiguous input (every batch of bins flattened from ``[B, T, C, H, W]``)
    keeps oneDNN converting layouts at each layer (``benchmarks/learned.py`` times the contiguous and the
    channels-last fused network side by side).
    """
    for p in model.parameters():
        if p.ndim == 4:
            p.data = p.data.contiguous(memory_format=torch.channels_last)
    for m in model.modules():
        if hasattr(m, "channels_last_input"):
            m.channels_last_input = True
    return model


def fold_batchnorm(model: torch.nn.Module) -> torch.nn.Module:
    """Fold each BatchNorm2d that follows a Conv2d/ConvTranspose2d in an ``nn.Sequential`` into it, in place.

    Inference only (``model`` must be in eval mode): the convolution takes the running statistics
    and affine of the BatchNorm as weight scale and bias, the BatchNorm becomes ``nn.Identity``, so
    outputs stay the same up to float rounding and one pass over each activation is saved. The
    state dict changes (no BatchNorm keys, convolution biases): fold a network after loading its
    weights, never before saving them.
    """
    if model.training:
        raise ModelSettingsError("fold_batchnorm: the model is in training mode; call model.eval() first")
    for module in list(model.modules()):
        if not isinstance(module, torch.nn.Sequential):
            continue
        for i in range(len(module) - 1):
            conv, bn = module[i], module[i + 1]
            if isinstance(conv, (torch.nn.Conv2d, torch.nn.ConvTranspose2d)) and type(bn) is torch.nn.BatchNorm2d:
                module[i] = fuse_conv_bn_eval(conv, bn, transpose=isinstance(conv, torch.nn.ConvTranspose2d))
                module[i + 1] = torch.nn.Identity()
    return model


#: Activation modules the fused convolution absorbs: ``(oneDNN post-op, its scalars)``.
_POST_OPS = {torch.nn.ReLU: ("relu", []), torch.nn.ReLU6: ("hardtanh", [0.0, 6.0])}


def _pointwise_available() -> bool:
    return torch.backends.mkldnn.is_available() and hasattr(torch.ops.mkldnn, "_convolution_pointwise")


_ACTIVATIONS = {"relu": lambda x, scalars: F.relu(x), "hardtanh": lambda x, scalars: F.hardtanh(x, *scalars)}


def conv2d_activation(x: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor | None, *, stride=(1, 1),
                      padding=(0, 0), dilation=(1, 1), groups: int = 1, post_op: str = "relu",
                      scalars=()) -> torch.Tensor:
    """``activation(conv2d(x, weight, bias))``; one oneDNN call when inferring on CPU.

    ``post_op``: ``"relu"`` or ``"hardtanh"`` (``scalars``: its min and max, e.g. ``(0, 6)`` for ReLU6).
    Under CPU autocast the operands are cast to the autocast dtype, as autocast does for conv2d.
    Falls back to the two PyTorch ops while autograd records, under a tracer, on other devices or
    without oneDNN.
    """
    if x.device.type != "cpu" or torch.is_grad_enabled() or torch.jit.is_tracing() or not _pointwise_available():
        return _ACTIVATIONS[post_op](F.conv2d(x, weight, bias, stride, padding, dilation, groups), scalars)
    dtype = torch.get_autocast_dtype("cpu") if torch.is_autocast_enabled("cpu") else x.dtype
    return torch.ops.mkldnn._convolution_pointwise(
        x.to(dtype), weight.to(dtype), None if bias is None else bias.to(dtype), list(padding), list(stride),
        list(dilation), groups, post_op, list(scalars), "")


class FusedConvActivation(torch.nn.Module):
    """A Conv2d and the ReLU/ReLU6 after it, run by :func:`conv2d_activation` (one pass over the output)."""

    def __init__(self, conv: torch.nn.Conv2d, activation: torch.nn.Module):
        super().__init__()
        self.conv = conv
        self.post_op, self.scalars = _POST_OPS[type(activation)]

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        conv = self.conv
        return conv2d_activation(x, conv.weight, conv.bias, stride=conv.stride, padding=conv.padding,
                                 dilation=conv.dilation, groups=conv.groups, post_op=self.post_op,
                                 scalars=self.scalars)


def fuse_activations(model: torch.nn.Module) -> torch.nn.Module:
    """Replace each Conv2d followed (after any ``nn.Identity``) by a ReLU/ReLU6 in an ``nn.Sequential`` with
    :class:`FusedConvActivation`, in place; eval mode only.

    Run :func:`fold_batchnorm` first: a BatchNorm between the two blocks the fusion.
    """
    if model.training:
        raise ModelSettingsError("fuse_activations: the model is in training mode; call model.eval() first")
    for module in list(model.modules()):
        if not isinstance(module, torch.nn.Sequential):
            continue
        for i in range(len(module)):
            conv = module[i]
            if type(conv) is not torch.nn.Conv2d or conv.padding_mode != "zeros" or isinstance(conv.padding, str):
                continue
            j = i + 1
            while j < len(module) and isinstance(module[j], torch.nn.Identity):
                j += 1
            if j < len(module) and type(module[j]) in _POST_OPS:
                module[i] = FusedConvActivation(conv, module[j])
                module[j] = torch.nn.Identity()
    return model


def prepare_for_inference(model: torch.nn.Module, precision: str = "fp32") -> torch.nn.Module:
    """All rewrites above, in place: eval mode, BatchNorm folded, activations fused, the modules' own
    inference rewrites (a ``fuse_for_inference`` method, e.g. the seeded network's two heads in one
    convolution), channels-last layout (in fp32 as in bf16; see :func:`to_channels_last`). What
    :func:`~hybridstereo.learned.predict` and ``hybridstereo eval`` do to a network they load themselves.
    ``precision`` is kept for callers that pass it; every precision gets the same rewrites."""
    model = fuse_activations(fold_batchnorm(model.eval()))
    for module in list(model.modules()):
        if hasattr(module, "fuse_for_inference"):
            module.fuse_for_inference()
    return to_channels_last(model)

