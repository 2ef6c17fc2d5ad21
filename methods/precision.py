"""Numeric precision of the learned methods: fp32, or bf16 / fp16 autocast.

One switch for training and inference (`--precision`, `train.precision`): `auto` takes
bf16 where the hardware has fast bf16 units (a CPU with AVX-512 BF16 or AMX, whose
oneDNN kernels make a 3x3x3 convolution up to 30x faster than PyTorch's native fp32
path; a CUDA device that supports bf16) and fp32 elsewhere. Only the matrix work runs in
low precision: the networks keep their softmaxes, depth regression and losses in fp32
(see `Stage1Net.forward`, `tsdf_loss`), and their 2D features too, which stage 2 and
Atlas average over views (`methods.volumetric.features.in_fp32`: in bf16 they cost
VolumeFusion 0.044 of F-score); bf16 needs no loss scaling.
"""
from __future__ import annotations

import contextlib

import torch

PRECISIONS = ("auto", "fp32", "bf16", "fp16")
_DTYPES = {"bf16": torch.bfloat16, "fp16": torch.float16}


BF16_CPU_FLAGS = ("avx512_bf16", "amx_bf16")  # /proc/cpuinfo names of the units oneDNN uses for bf16


def cpu_flags(path: str = "/proc/cpuinfo") -> set[str] | None:
    """The CPU's feature flags (Linux /proc/cpuinfo); None where they cannot be read."""
    try:
        with open(path) as f:
            for line in f:
                if line.startswith("flags"):
                    return set(line.split(":", 1)[1].split())
    except OSError:
        return None
    return set()


def cpu_bf16_units() -> list[str]:
    """The bf16 units this CPU has (of BF16_CPU_FLAGS): from /proc/cpuinfo, or where it
    cannot be read from torch's own probes."""
    flags = cpu_flags()
    if flags is not None:
        return [f for f in BF16_CPU_FLAGS if f in flags]
    probes = {"avx512_bf16": "_is_avx512_bf16_supported", "amx_bf16": "_is_amx_tile_supported"}
    return [f for f, name in probes.items() if bool(getattr(torch.cpu, name, lambda: False)())]


def cpu_has_fast_bf16() -> bool:
    """Whether this CPU has bf16 matrix units (AVX-512 BF16 or AMX) for oneDNN; without
    them bf16 is emulated in fp32 and slower than fp32 itself."""
    return bool(cpu_bf16_units())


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


def describe_precision(precision: str, device: str | torch.device) -> tuple[str, str]:
    """(resolved precision, why) for the run's first line: what `precision` becomes on
    `device` and the hardware fact that decided it."""
    resolved = resolve_precision(precision, device)
    kind = torch.device(device).type
    if precision != "auto":
        return resolved, f"--precision {precision} asked for"
    if kind == "cuda":
        fast = torch.cuda.is_bf16_supported()
        return resolved, f"CUDA device {'supports' if fast else 'does not support'} bf16"
    units = cpu_bf16_units()
    if units:
        return resolved, f"the CPU has bf16 units ({', '.join(units)})"
    return resolved, f"the CPU has no bf16 unit ({' / '.join(BF16_CPU_FLAGS)} absent): bf16 would be emulated, slower than fp32"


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


__all__ = ["PRECISIONS", "autocast", "cpu_bf16_units", "cpu_has_fast_bf16", "describe_precision", "geometry_dtype", "resolve_precision"]
