"""3D convolution of one volume on CPU through oneDNN, by cutting it into two slabs.

For a batch of one, PyTorch's CPU dispatcher ("for some case, native is faster") sends a
3x3x3 convolution whose N*C*D*H is at most 20480 to its native `slow_conv3d`, which is
5-10x slower than oneDNN here, forward and backward (measured with torch 2.13 on this
machine: C=16 at 32x20x32, 147 ms vs 15 ms for forward+backward). Stage 2's volumes are
exactly such single volumes with few channels. `conv3d` cuts the volume along its first
spatial axis into two slabs (each with the halo its outputs need), convolves them as a
batch of two, which takes the oneDNN path, and concatenates: the same numbers, the same
gradients, a copy of the halo more. Other devices, dtypes and batches go to F.conv3d.
"""
from __future__ import annotations

import torch
import torch.nn as nn
import torch.nn.functional as F


NATIVE_LIMIT = 20480  # the dispatcher's bound on N*C*D*H below which it picks slow_conv3d


def _triple(v) -> tuple[int, int, int]:
    return tuple(v) if isinstance(v, (tuple, list)) else (v, v, v)


def conv3d(x: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor | None = None, stride=1, padding=0) -> torch.Tensor:
    """F.conv3d(x, weight, bias, stride, padding) (dilation 1, groups 1)."""
    stride, padding = _triple(stride), _triple(padding)
    k = weight.shape[2]
    if (x.device.type != "cpu" or x.dtype != torch.float32 or x.dim() != 5 or x.shape[0] != 1
            or x.shape[1] * x.shape[2] * x.shape[3] > NATIVE_LIMIT):
        return F.conv3d(x, weight, bias, stride, padding)
    s, p = stride[0], padding[0]
    n_out = (x.shape[2] + 2 * p - k) // s + 1
    if n_out < 2:
        return F.conv3d(x, weight, bias, stride, padding)
    half = -(-n_out // 2)
    span = (half - 1) * s + k  # input slices of `half` outputs
    need = half * s + span  # padded length both slabs read
    xp = F.pad(x, (0, 0, 0, 0, p, max(need - x.shape[2] - p, p)))
    slabs = torch.cat([xp[:, :, :span], xp[:, :, half * s: half * s + span]])
    y = F.conv3d(slabs, weight, bias, stride, (0,) + padding[1:])
    return torch.cat([y[:1], y[1:]], dim=2)[:, :, :n_out]


class Conv3d(nn.Conv3d):
    """nn.Conv3d that convolves a single CPU volume through `conv3d` (dilation 1, groups 1)."""

    def _conv_forward(self, input, weight, bias):
        if self.dilation != (1, 1, 1) or self.groups != 1 or self.padding_mode != "zeros" or isinstance(self.padding, str):
            return super()._conv_forward(input, weight, bias)
        return conv3d(input, weight, bias, self.stride, self.padding)
