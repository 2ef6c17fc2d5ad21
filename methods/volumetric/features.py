"""2D feature extractor: B x 3 x H x W colour in [0, 1] -> B x C x H/s x W/s features
(s = feature_stride, a power of two; the paper's 1/4 resolution, C = 32)."""
from __future__ import annotations

import functools
import math

import torch
import torch.nn as nn

from methods.volumetric.hourglass import make_norm

# ImageNet statistics: a conventional input normalisation, not a paper number
_MEAN = (0.485, 0.456, 0.406)
_STD = (0.229, 0.224, 0.225)


def in_fp32(forward):
    """A 2D extractor's forward run in fp32 under any autocast: stage 2 and Atlas average
    these features over views, and bf16's 8-bit mantissa there cost VolumeFusion 0.044 of
    F-score on the quick benchmark (0.529 -> 0.485; with the features in fp32 and the rest
    in bf16: 0.531). The 2D convolutions are a small share of the networks' time."""
    @functools.wraps(forward)
    def run(self, image: torch.Tensor) -> torch.Tensor:
        with torch.autocast(image.device.type, enabled=False):
            return forward(self, image.float())
    return run


def conv2d(cin: int, cout: int, norm: str, stride: int = 1, relu: bool = True) -> nn.Sequential:
    layers = [nn.Conv2d(cin, cout, 3, stride=stride, padding=1, bias=False), make_norm(norm, cout, 2)]
    if relu:
        layers.append(nn.ReLU(inplace=True))
    return nn.Sequential(*layers)


class ResBlock2d(nn.Module):
    def __init__(self, channels: int, norm: str):
        super().__init__()
        self.body = nn.Sequential(conv2d(channels, channels, norm), conv2d(channels, channels, norm, relu=False))

    def forward(self, x):
        return torch.relu(x + self.body(x))


class FeatureExtractor(nn.Module):
    """A stride-1 stem, then one stride-2 level (conv + residual block) per halving, then a
    1x1 projection to `channels`."""

    def __init__(self, channels: int = 32, stride: int = 4, norm: str = "group"):
        super().__init__()
        levels = int(round(math.log2(stride)))
        if 2**levels != stride or stride < 1:
            raise ValueError(f"feature_stride must be a power of two, got {stride}")
        self.stride = stride
        width = max(8, channels // 2)
        layers = [conv2d(3, width, norm), ResBlock2d(width, norm)]
        cin = width
        for _ in range(levels):
            layers += [conv2d(cin, channels, norm, stride=2), ResBlock2d(channels, norm)]
            cin = channels
        self.body = nn.Sequential(*layers)
        self.out = nn.Conv2d(cin, channels, 1)
        self.register_buffer("mean", torch.tensor(_MEAN).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(_STD).view(1, 3, 1, 1), persistent=False)

    @in_fp32
    def forward(self, image: torch.Tensor) -> torch.Tensor:
        """image: B x 3 x H x W in [0, 1], H and W multiples of the stride."""
        h, w = image.shape[-2:]
        if h % self.stride or w % self.stride:
            raise ValueError(f"image size {h} x {w} is not a multiple of the feature stride {self.stride}")
        return self.out(self.body((image - self.mean) / self.std))


FEATURE_BACKBONES = ("scratch", "efficientnet_lite0")


def make_feature_extractor(channels: int, stride: int, norm: str, backbone: str = "scratch") -> nn.Module:
    """The 2D extractor a FeatureConfig names (`feature_backbone`): same input and output."""
    if backbone == "scratch":
        return FeatureExtractor(channels, stride, norm)
    if backbone == "efficientnet_lite0":
        from methods.volumetric.pretrained import PretrainedFeatureExtractor

        return PretrainedFeatureExtractor(channels, stride)
    raise ValueError(f"feature_backbone must be one of {', '.join(FEATURE_BACKBONES)}, got {backbone!r}")
