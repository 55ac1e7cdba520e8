"""Convolution blocks of ActiveEventNet (DESIGN §6): MobileNetV2, MobileNetV1 and standard-conv variants.

Every block maps ``[B, C_in, H, W]`` to ``[B, C_out, H / stride, W / stride]``. The standard-conv
blocks have the same interface and receptive field as their MobileNet twins (dense 3×3 convolutions
instead of depthwise + pointwise); they exist for the paper's MobileNet ablation.
"""

from __future__ import annotations

from torch import nn


def conv_bn(in_ch: int, out_ch: int, kernel: int, *, stride: int = 1, dilation: int = 1,
            groups: int = 1) -> nn.Sequential:
    """``kernel×kernel`` convolution (no bias, 'same' padding for odd kernels) followed by BatchNorm."""
    pad = dilation * (kernel - 1) // 2
    return nn.Sequential(
        nn.Conv2d(in_ch, out_ch, kernel, stride=stride, padding=pad, dilation=dilation, groups=groups, bias=False),
        nn.BatchNorm2d(out_ch),
    )


class MBV2(nn.Module):
    """MobileNetV2 inverted residual: 1×1 expand + BN + ReLU6, 3×3 depthwise + BN + ReLU6, 1×1 project + BN.

    The input is added back when ``stride == 1`` and ``in_ch == out_ch``. With ``expansion == 1`` the
    expansion convolution is left out (as in MobileNetV2).
    """

    def __init__(self, in_ch: int, out_ch: int, *, stride: int = 1, expansion: int = 3, dilation: int = 1):
        super().__init__()
        hidden = int(in_ch * expansion)
        layers: list[nn.Module] = []
        if expansion != 1:
            layers += [*conv_bn(in_ch, hidden, 1), nn.ReLU6(inplace=True)]
        layers += [*conv_bn(hidden, hidden, 3, stride=stride, dilation=dilation, groups=hidden), nn.ReLU6(inplace=True),
                   *conv_bn(hidden, out_ch, 1)]
        self.conv = nn.Sequential(*layers)
        self.residual = stride == 1 and in_ch == out_ch

    def forward(self, x):
        out = self.conv(x)
        return x + out if self.residual else out


class StandardV2(nn.Module):
    """Standard-convolution twin of :class:`MBV2`: 3×3 conv + BN + ReLU6, 3×3 conv + BN (residual as MBV2)."""

    def __init__(self, in_ch: int, out_ch: int, *, stride: int = 1, expansion: int = 3, dilation: int = 1):
        super().__init__()
        del expansion  # the dense block has no expansion stage; accepted for interface parity with MBV2
        self.conv = nn.Sequential(*conv_bn(in_ch, out_ch, 3, stride=stride, dilation=dilation), nn.ReLU6(inplace=True),
                                  *conv_bn(out_ch, out_ch, 3, dilation=dilation))
        self.residual = stride == 1 and in_ch == out_ch

    def forward(self, x):
        out = self.conv(x)
        return x + out if self.residual else out


def _separable(in_ch: int, out_ch: int, *, stride: int, dilation: int, relu_after: bool) -> list[nn.Module]:
    layers = [*conv_bn(in_ch, in_ch, 3, stride=stride, dilation=dilation, groups=in_ch), nn.ReLU6(inplace=True),
              *conv_bn(in_ch, out_ch, 1)]
    return layers + [nn.ReLU6(inplace=True)] if relu_after else layers


class MBV1(nn.Module):
    """MobileNetV1 residual: two depthwise-separable units (ReLU6 after the first only) plus a skip.

    The skip is the identity, or 1×1 conv + BN when the stride or the channel count changes.
    """

    def __init__(self, in_ch: int, out_ch: int, *, stride: int = 1, dilation: int = 1):
        super().__init__()
        self.conv = nn.Sequential(*_separable(in_ch, out_ch, stride=stride, dilation=dilation, relu_after=True),
                                  *_separable(out_ch, out_ch, stride=1, dilation=dilation, relu_after=False))
        self.skip = conv_bn(in_ch, out_ch, 1, stride=stride) if stride != 1 or in_ch != out_ch else nn.Identity()

    def forward(self, x):
        return self.conv(x) + self.skip(x)


class StandardV1(nn.Module):
    """Standard-convolution twin of :class:`MBV1`: 3×3 conv + BN + ReLU6, 3×3 conv + BN, plus the same skip."""

    def __init__(self, in_ch: int, out_ch: int, *, stride: int = 1, dilation: int = 1):
        super().__init__()
        self.conv = nn.Sequential(*conv_bn(in_ch, out_ch, 3, stride=stride, dilation=dilation), nn.ReLU6(inplace=True),
                                  *conv_bn(out_ch, out_ch, 3, dilation=dilation))
        self.skip = conv_bn(in_ch, out_ch, 1, stride=stride) if stride != 1 or in_ch != out_ch else nn.Identity()

    def forward(self, x):
        return self.conv(x) + self.skip(x)


#: conv type name -> (inverted-residual block, residual block)
BLOCKS = {"mobilenet": (MBV2, MBV1), "standard": (StandardV2, StandardV1)}
