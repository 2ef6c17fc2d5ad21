"""Numeric precision of the learned methods: fp32, or bf16 / fp16 autocast.

One switch for training and inference (`--precision`, `train.precision`): `auto` takes
bf16 where the hardware has fast bf16 units (a CPU with AVX-512 BF16 or AMX, whose
oneDNN kernels make a 3x3x3 convolution up to 30x faster than PyTorch's native fp32
path; a CUDA device that supports bf16) and fp32 elsewhere. Only the matrix work runs in
low precision: the networks keep their softmaxes, depth regression and losses in fp32
(see `Stage1Net.forward`, `tsdf_loss`), and bf16 needs no loss scaling.
"""
from __future__ import annotations

import contextlib

import torch

PRECISIONS = ("auto", "fp32", "bf16", "fp16")
_DTYPES = {"bf16": torch.bfloat16, "fp16": torch.float16}


def cpu_has_fast_bf16() -> bool:
    """Whether this CPU has bf16 matrix units (AVX-512 BF16 or AMX tiles) for oneDNN."""
    probes = ("_is_avx512_bf16_supported", "_is_amx_tile_supported")
    return any(bool(getattr(torch.cpu, name, lambda: False)()) for name in probes)


def resolve_precision(precision: str, device: str | torch.device) -> str:
    """The precision to run in on `device`: 'fp32', 'bf16' or 'fp16'.

    'auto' picks bf16 where the device computes it fast, else fp32; 'fp16' is CUDA only."""
    if precision not in PRECISIONS:
        raise ValueError(f"unknown precision {precision!r}; known: {', '.join(PRECISIONS)}")
    kind = torch.device(device).type
    if precision == "auto":
        if kind == "cuda":
            return "bf16" if torch.cuda.is_bf16_supported() else "fp32"
        return "bf16" if kind == "cpu" and cpu_has_fast_bf16() else "fp32"
    if precision == "fp16" and kind != "cuda":
        raise ValueError("precision fp16 needs a CUDA device; use bf16 or fp32 on the CPU")
    return precision


def geometry_dtype(dtype: torch.dtype) -> torch.dtype:
    """The dtype for cameras, sample grids and coordinates beside tensors of `dtype`: never
    below fp32 (bf16 keeps 8 bits of mantissa: pixel 64 +- 0.25)."""
    return torch.promote_types(dtype, torch.float32)


def autocast(device: str | torch.device, precision: str):
    """A context that runs the enclosed forward pass in `precision` (an already resolved
    'fp32', 'bf16' or 'fp16') on `device`."""
    if precision == "fp32":
        return contextlib.nullcontext()
    return torch.autocast(torch.device(device).type, dtype=_DTYPES[precision])


__all__ = ["PRECISIONS", "autocast", "cpu_has_fast_bf16", "geometry_dtype", "resolve_precision"]
