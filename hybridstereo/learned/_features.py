"""Feature extractor and channel reduction of ActiveEventNet (DESIGN §6 steps 1–2).

``[B, C_in, H, W]`` event images → ``[B, 32, H/4, W/4]`` matching features.
"""

from __future__ import annotations

import torch
from torch import nn

from ._blocks import BLOCKS, conv_bn
from ._inference import cat_channels

FEATURE_CHANNELS = 32


class FeatureExtractor(nn.Module):
    """MobileStereoNet-style extractor: 1/2-res MBV2 stem, four MBV1 stages, ``concat(l2, l3, l4)``.

    Output ``[B, 320, H/4, W/4]`` (64 + 128 + 128 channels).
    """

    out_channels = 320

    def __init__(self, *, in_channels: int = 3, conv: str = "mobilenet"):
        super().__init__()
        v2, v1 = BLOCKS[conv]
        self.stem = nn.Sequential(v2(in_channels, 32, stride=2, expansion=3), nn.ReLU(inplace=True),
                                  v2(32, 32, expansion=3), nn.ReLU(inplace=True),
                                  v2(32, 32, expansion=3), nn.ReLU(inplace=True))

        def stage(in_ch, out_ch, count, stride=1, dilation=1):
            blocks = [v1(in_ch, out_ch, stride=stride, dilation=dilation)]
            blocks += [v1(out_ch, out_ch, dilation=dilation) for _ in range(count - 1)]
            return nn.Sequential(*blocks)

        self.layer1 = stage(32, 32, 3)
        self.layer2 = stage(32, 64, 16, stride=2)
        self.layer3 = stage(64, 128, 3)
        self.layer4 = stage(128, 128, 3, dilation=2)

    def forward(self, x):
        # the stem always runs in float32, also under bf16 autocast: the event image is a constant
        # background with sparse events, and a bf16 stem loses the events' small differences
        # (measured with the shipped weights: 29 % mean relative feature error with a bf16 stem, 5 %
        # with a float32 one, for 3 % of the network's time)
        with torch.autocast(x.device.type, enabled=False):
            x = self.stem(x.float())
        x = self.layer1(x)
        l2 = self.layer2(x)
        l3 = self.layer3(l2)
        l4 = self.layer4(l3)
        return cat_channels((l2, l3, l4))


class ChannelReduction(nn.Module):
    """1×1 convolutions 320→256→128→64 (+BN+ReLU), then 1×1 64→32 with bias: ``[B, 320, h, w] → [B, 32, h, w]``."""

    def __init__(self, in_channels: int = 320):
        super().__init__()
        layers: list[nn.Module] = []
        for a, b in ((in_channels, 256), (256, 128), (128, 64)):
            layers += [*conv_bn(a, b, 1), nn.ReLU(inplace=True)]
        layers.append(nn.Conv2d(64, FEATURE_CHANNELS, 1))
        self.net = nn.Sequential(*layers)

    def forward(self, x):
        return self.net(x)


class FeatureNet(nn.Module):
    """Extractor + reduction, shared by the left and right views: ``[B, C_in, H, W] → [B, 32, H/4, W/4]``."""

    def __init__(self, *, in_channels: int = 3, conv: str = "mobilenet"):
        super().__init__()
        self.extract = FeatureExtractor(in_channels=in_channels, conv=conv)
        self.reduce = ChannelReduction(FeatureExtractor.out_channels)
        self.channels_last_input = False  # set by learned.to_channels_last (inference)

    def forward(self, x):
        if self.channels_last_input:
            x = x.contiguous(memory_format=torch.channels_last)
        return self.reduce(self.extract(x))
