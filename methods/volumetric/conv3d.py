"""3D convolution of one volume on CPU through oneDNN, whatever its size.

For a batch of one, PyTorch's CPU dispatcher ("for some case, native is faster") sends a
3x3x3 convolution whose N*C*D*H is at most 20480 to its native `slow_conv3d`, which is
5-20x slower than oneDNN here, forward and backward (measured with torch 2.13 on an AMD
EPYC core: C=8 at 48x48x64, 186 ms vs 10 ms forward; C=16 at 32x20x32, 147 ms vs 15 ms
forward+backward). Stage 1's cost volume and stage 2's and Atlas's volumes are exactly
such single volumes with few channels. `conv3d` calls oneDNN's convolution
(`torch.mkldnn_convolution`, which has its own autograd formula) for them: the same
numbers, the same gradients. (It once cut the volume into two slabs, a batch of two, to
reach the same kernel: 40 % slower for the copies.) A channels-last volume
(memory_format=torch.channels_last_3d, methods.volumetric.hourglass) runs faster still.
Other devices, dtypes and batches, and builds without oneDNN, go to F.conv3d.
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
    if (x.device.type != "cpu" or x.dtype != torch.float32 or x.dim() != 5 or x.shape[0] != 1
            or x.shape[1] * x.shape[2] * x.shape[3] > NATIVE_LIMIT or not torch.backends.mkldnn.is_available()):
        return F.conv3d(x, weight, bias, stride, padding)
    return torch.mkldnn_convolution(x, weight, bias, _triple(padding), _triple(stride), (1, 1, 1), 1)


class Conv3d(nn.Conv3d):
    """nn.Conv3d that convolves a single CPU volume through `conv3d` (dilation 1, groups 1)."""

    def _conv_forward(self, input, weight, bias):
        if self.dilation != (1, 1, 1) or self.groups != 1 or self.padding_mode != "zeros" or isinstance(self.padding, str):
            return super()._conv_forward(input, weight, bias)
        return conv3d(input, weight, bias, self.stride, self.padding)
