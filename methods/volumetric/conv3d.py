"""3D convolution of one volume on CPU through oneDNN, whatever its size.

For a batch of one, PyTorch's CPU dispatcher ("for some case, native is faster") sends a
3x3x3 convolution whose N*C*D*H is at most 20480 to its native `slow_conv3d`, which is
5-20x slower than oneDNN here (torch 2.13, one AMD EPYC core: C=8 at 48x48x64, 186 ms vs 10
ms forward; C=16 at 32x20x32, 147 ms vs 15 ms forward+backward). Stage 1's cost volume and
stage 2's and Atlas's volumes are exactly such single volumes with few channels. `conv3d`
reaches oneDNN two ways, the same numbers either way:
- without gradients (inference), `torch.mkldnn_convolution` directly (9.7 ms against 14.2
  ms for the slabs below at C=8, 48x48x64, channels-last);
- with them (training), by cutting the volume along its first spatial axis into two slabs
  (each with the halo its outputs need) convolved as a batch of two and concatenated: the
  dispatcher then runs the backward in oneDNN too, where mkldnn_convolution's own backward
  falls back to the native kernels (4.7x slower a training step of stage 1's hourglass).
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
    stride, padding = _triple(stride), _triple(padding)
    if (x.device.type != "cpu" or x.dtype != torch.float32 or x.dim() != 5 or x.shape[0] != 1
            or x.shape[1] * x.shape[2] * x.shape[3] > NATIVE_LIMIT or not torch.backends.mkldnn.is_available()):
        return F.conv3d(x, weight, bias, stride, padding)
    needs_grad = torch.is_grad_enabled() and any(t is not None and t.requires_grad for t in (x, weight, bias))
    if not needs_grad:
        return torch.mkldnn_convolution(x, weight, bias, padding, stride, (1, 1, 1), 1)
    return _two_slabs(x, weight, bias, stride, padding)


def _two_slabs(x, weight, bias, stride, padding) -> torch.Tensor:
    """The convolution of a single volume as a batch of two overlapping slabs."""
    k = weight.shape[2]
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
