"""Stacked hourglass 3D CNN (PSMNet style), generic: stage 1 aggregates its cost volume
with it (heads: cost 1 x D x H x W, overlap 2 x D x H x W), and the TSDF head of stage 2
and Atlas (methods.volumetric.tsdf_head) is one.

Normalisation is GroupNorm by default: SyncBatchNorm is GPU only and BatchNorm breaks with
batch 1. Inputs of any size are padded up to a multiple of 4 (two stride-2 levels) and
the outputs cropped back, so volumes need no special sizes.
"""
from __future__ import annotations

import torch
import torch.nn as nn
import torch.nn.functional as F

from methods.volumetric.conv3d import Conv3d


class GroupNorm(nn.GroupNorm):
    """nn.GroupNorm (the same parameters and outputs) whose bf16 channels-last volumes on
    the CPU are normalised in fp32: PyTorch's CPU kernel for that case is several times
    slower than its fp32 one (4.5 ms against 1.0 for 8 x 48 x 48 x 64), and the result,
    rounded to bf16, is bit for bit the same."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if (x.device.type == "cpu" and x.dtype == torch.bfloat16 and x.dim() == 5
                and x.is_contiguous(memory_format=torch.channels_last_3d) and not x.is_contiguous()):
            return F.group_norm(x.float(), self.num_groups, self.weight, self.bias, self.eps).to(torch.bfloat16)
        return super().forward(x)


def make_norm(kind: str, channels: int, dims: int) -> nn.Module:
    """'group' (GroupNorm, up to 8 groups that divide `channels`), 'batch', or 'none'."""
    if kind == "group":
        groups = max(g for g in (8, 4, 2, 1) if channels % g == 0)
        return GroupNorm(groups, channels)
    if kind == "batch":
        return nn.BatchNorm3d(channels) if dims == 3 else nn.BatchNorm2d(channels)
    if kind == "none":
        return nn.Identity()
    raise ValueError(f"unknown norm {kind!r}: expected group, batch or none")


def conv_block(cin: int, cout: int, norm: str, stride: int = 1, relu: bool = True) -> nn.Sequential:
    """3x3x3 convolution (padding 1), norm, ReLU (unless relu=False)."""
    layers = [Conv3d(cin, cout, 3, stride=stride, padding=1, bias=False), make_norm(norm, cout, 3)]
    if relu:
        layers.append(nn.ReLU(inplace=True))
    return nn.Sequential(*layers)


def deconv_block(cin: int, cout: int, norm: str) -> nn.Sequential:
    """Doubles every spatial size exactly (kernel 4, stride 2, padding 1)."""
    return nn.Sequential(nn.ConvTranspose3d(cin, cout, 4, stride=2, padding=1, bias=False), make_norm(norm, cout, 3))


class Hourglass3D(nn.Module):
    """One hourglass: two stride-2 levels down (width -> 2 width), two up, skip connections.
    Input and output: B x width x D x H x W with D, H, W multiples of 4."""

    def __init__(self, width: int, norm: str = "group"):
        super().__init__()
        w2 = 2 * width
        self.down1 = nn.Sequential(conv_block(width, w2, norm, stride=2), conv_block(w2, w2, norm))
        self.down2 = nn.Sequential(conv_block(w2, w2, norm, stride=2), conv_block(w2, w2, norm))
        self.up1 = deconv_block(w2, w2, norm)
        self.up2 = deconv_block(w2, width, norm)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        d1 = self.down1(x)
        d2 = self.down2(d1)
        u1 = F.relu(self.up1(d2) + d1, inplace=True)
        return self.up2(u1) + x


class StackedHourglass3D(nn.Module):
    """Stem (in_channels -> width), `stacks` residual hourglasses, then one head per entry of
    `heads` ({name: out_channels}) on the last stack's output.

    forward(x: B x in_channels x D x H x W) -> {name: B x out_channels x D x H x W}.
    """

    def __init__(self, in_channels: int, width: int, stacks: int, heads: dict[str, int], norm: str = "group"):
        super().__init__()
        if stacks < 1:
            raise ValueError(f"hourglass stacks must be >= 1, got {stacks}")
        self.stem = nn.Sequential(conv_block(in_channels, width, norm), conv_block(width, width, norm))
        self.stem_res = nn.Sequential(conv_block(width, width, norm), conv_block(width, width, norm, relu=False))
        self.stacks = nn.ModuleList(Hourglass3D(width, norm) for _ in range(stacks))
        self.heads = nn.ModuleDict(
            {
                name: nn.Sequential(conv_block(width, width, norm), Conv3d(width, ch, 3, padding=1, bias=True))
                for name, ch in heads.items()
            }
        )

    def forward(self, x: torch.Tensor) -> dict[str, torch.Tensor]:
        size = x.shape[-3:]
        pad = [(-s) % 4 for s in size]
        if any(pad):
            # F.pad takes the last dimension first
            x = F.pad(x, (0, pad[2], 0, pad[1], 0, pad[0]))
        if x.device.type == "cpu" and not torch.is_grad_enabled():
            # inference: oneDNN's 3D convolutions of few channels run faster on channels-last
            # volumes (stage 1's 24 x 48 x 48 x 64 cost volume, 1.5x); a training step does not
            # (its backward is slower there): methods/volumetric/conv3d.py
            x = x.contiguous(memory_format=torch.channels_last_3d)
        x = self.stem(x)
        x = F.relu(x + self.stem_res(x), inplace=True)
        for hg in self.stacks:
            x = F.relu(hg(x), inplace=True)
        d, h, w = size
        return {name: head(x)[..., :d, :h, :w] for name, head in self.heads.items()}
