"""The JSON codec of result files (metrics.json, shared_depth.json, cameras.json).

JSON has no inf/nan: they are stored as the strings 'inf', '-inf', 'nan' and read back
as floats. numpy scalars become Python numbers, small arrays lists (a large one a short
description: a method's free-form `info` must not bloat a row's file).
"""
from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np

from geometry.files import atomic_write_text

_NON_FINITE = ("inf", "-inf", "nan")
_LARGEST_STORED_ARRAY = 64  # elements; a larger array in `info` is stored as its dtype and shape


def encode(value):
    """`value` made JSON-safe (inf/nan as strings, numpy as Python)."""
    if isinstance(value, dict):
        return {k: encode(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [encode(v) for v in value]
    if isinstance(value, (np.floating, np.integer, np.bool_)):
        value = value.item()
    if isinstance(value, np.ndarray):
        return encode(value.tolist()) if value.size <= _LARGEST_STORED_ARRAY else f"array {value.dtype} {value.shape}"
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    return value


def decode(value):
    """The inverse of `encode` for what JSON gives back: 'inf', '-inf', 'nan' as floats."""
    if isinstance(value, dict):
        return {k: decode(v) for k, v in value.items()}
    if isinstance(value, list):
        return [decode(v) for v in value]
    if isinstance(value, str) and value in _NON_FINITE:
        return float(value)
    return value


def dumps(data: dict) -> str:
    # default=str: a method's free-form `info` may hold objects JSON has no type for
    return json.dumps(encode(data), indent=2, sort_keys=True, allow_nan=False, default=str) + "\n"


def write_json(path: str | os.PathLike, data: dict) -> None:
    """`data` as JSON at `path`, atomically (temp file and rename)."""
    atomic_write_text(path, dumps(data))


def read_json(path: str | os.PathLike, data: bytes | None = None) -> dict:
    """A result file (or `data`, its bytes as already read) with inf/nan restored; a
    one-line ValueError naming the file when it cannot be read."""
    try:
        return decode(json.loads(Path(path).read_bytes() if data is None else data))
    except (OSError, ValueError) as e:
        raise ValueError(f"{path}: cannot read result file ({e})") from e
