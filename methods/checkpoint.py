"""Checkpoints of learned methods: a versioned, code-free file format.

A checkpoint is a dict saved by `torch.save` and read back with
`torch.load(..., weights_only=True)`, so a file from a stranger can hold tensors and plain
containers but never runs code. Keys:

    format_version  int, FORMAT_VERSION when written
    task            str, the training task / network it belongs to ("volumefusion-stage1")
    config          dict, the full config (dataclasses.asdict) the network was built from
    model           state_dict
    ... anything else plain (optimizer state, epoch, step, RNG states as tensors)
"""
from __future__ import annotations

import os
import pickle
from pathlib import Path

import torch

from geometry.files import atomic_write

FORMAT_VERSION = 1


class CheckpointError(ValueError):
    """A checkpoint that cannot be used: unreadable, old format, wrong task or config."""


def _first_line(e: BaseException) -> str:
    lines = str(e).strip().splitlines()
    return f"{type(e).__name__}: {lines[0] if lines else ''}".rstrip(": ")


def save_checkpoint(path: str | os.PathLike, *, task: str, config: dict, model: dict, **extra) -> Path:
    """Write a checkpoint atomically (geometry.files.atomic_write). `model` is a state_dict."""
    payload = {"format_version": FORMAT_VERSION, "task": task, "config": config, "model": model, **extra}
    return atomic_write(path, lambda f: torch.save(payload, f))


def load_checkpoint(path: str | os.PathLike, task: str | None = None, map_location="cpu") -> dict:
    """Read a checkpoint safely (weights_only=True) and check its format version and task."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"checkpoint {path} does not exist")
    try:
        ckpt = torch.load(path, map_location=map_location, weights_only=True)
    except pickle.UnpicklingError as e:
        if "weights only" in str(e).lower() or "weights_only" in str(e):
            # PyTorch's own text runs to ten lines and suggests weights_only=False: never that
            raise CheckpointError(f"checkpoint {path} cannot be read safely: it holds code (pickled Python objects "
                                  "besides tensors) and is refused") from None
        raise CheckpointError(f"checkpoint {path} cannot be read ({_first_line(e)})") from None
    except Exception as e:  # noqa: BLE001 - any other unpickling failure is a bad file
        raise CheckpointError(f"checkpoint {path} cannot be read ({_first_line(e)})") from None
    if not isinstance(ckpt, dict) or "format_version" not in ckpt:
        raise CheckpointError(f"checkpoint {path} is not a reconbench checkpoint (no format_version)")
    version = ckpt["format_version"]
    if version != FORMAT_VERSION:
        raise CheckpointError(
            f"checkpoint {path} has format version {version}, this reconbench reads version "
            f"{FORMAT_VERSION}: retrain it with `reconbench train`"
        )
    for key in ("task", "config", "model"):
        if key not in ckpt:
            raise CheckpointError(f"checkpoint {path} lacks {key!r}")
    if task is not None and ckpt["task"] != task:
        raise CheckpointError(f"checkpoint {path} belongs to task {ckpt['task']!r}, expected {task!r}")
    return ckpt


def config_mismatch(saved: dict, current: dict, fields: dict[str, tuple[str, ...]]) -> list[str]:
    """Differences between two config dicts on the named fields ({section: (field, ...)}),
    as 'section.field: checkpoint X, config Y' lines (empty when they agree)."""
    out = []
    for section, names in fields.items():
        a, b = saved.get(section, {}) or {}, current.get(section, {}) or {}
        for name in names:
            va, vb = a.get(name), b.get(name)
            if isinstance(va, (list, tuple)):
                va = list(va)
            if isinstance(vb, (list, tuple)):
                vb = list(vb)
            if va != vb:
                out.append(f"{section}.{name}: checkpoint {va!r}, config {vb!r}")
    return out


def with_defaults(saved: dict, defaults: dict) -> dict:
    """A saved config dict whose sections also hold the fields it lacks (fields added after the
    checkpoint was trained) at their defaults: the value the checkpoint was trained with."""
    out = dict(saved)
    for section, values in defaults.items():
        if isinstance(values, dict) and isinstance(saved.get(section, {}), dict):
            out[section] = {**values, **(saved.get(section) or {})}
    return out


def check_config(path, saved: dict, current: dict, fields: dict[str, tuple[str, ...]]) -> None:
    """Raise CheckpointError naming every architecture field where the checkpoint's config
    and the current one disagree."""
    diffs = config_mismatch(saved, current, fields)
    if diffs:
        raise CheckpointError(f"checkpoint {path} does not fit the config: " + "; ".join(diffs))


def load_model_state(model: torch.nn.Module, state: dict, path) -> None:
    """model.load_state_dict(state) with a clear error instead of PyTorch's wall of text."""
    own = model.state_dict()
    missing = sorted(set(own) - set(state))
    unexpected = sorted(set(state) - set(own))
    wrong = sorted(k for k in set(own) & set(state) if tuple(own[k].shape) != tuple(state[k].shape))
    if missing or unexpected or wrong:
        parts = []
        if missing:
            parts.append(f"missing {len(missing)} tensors (e.g. {missing[0]})")
        if unexpected:
            parts.append(f"{len(unexpected)} unexpected tensors (e.g. {unexpected[0]})")
        if wrong:
            k = wrong[0]
            parts.append(f"{len(wrong)} shape mismatches (e.g. {k}: {tuple(state[k].shape)} vs {tuple(own[k].shape)})")
        raise CheckpointError(f"checkpoint {path} does not fit the model: " + ", ".join(parts))
    model.load_state_dict(state)


def load_matching_state(model: torch.nn.Module, state: dict, path) -> tuple[int, str]:
    """Copy into `model` the tensors of `state` (another network's weights, e.g. a stage-1
    checkpoint into VolumeFusionNet or AtlasNet) whose names match under one prefix ("" or a
    child module's name, e.g. "stage1."), choosing the prefix that matches most tensors.
    Shapes must agree. Returns (tensors copied, prefix); none matching is an error."""
    own = model.state_dict()
    prefixes = [""] + [f"{name}." for name, _ in model.named_children()]
    best = max(prefixes, key=lambda p: sum(p + k in own for k in state))
    matched = {best + k: v for k, v in state.items() if best + k in own}
    if not matched:
        raise CheckpointError(f"checkpoint {path}: none of its tensors has a name of this model's")
    wrong = [k for k, v in matched.items() if tuple(v.shape) != tuple(own[k].shape)]
    if wrong:
        k = wrong[0]
        raise CheckpointError(f"checkpoint {path}: {len(wrong)} tensors differ in shape "
                              f"(e.g. {k}: {tuple(matched[k].shape)} vs {tuple(own[k].shape)})")
    model.load_state_dict(matched, strict=False)
    return len(matched), best
