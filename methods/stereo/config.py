"""Typed configs of the classical methods from a dataclass, a dict, or a YAML file,
with `key=value` overrides (dotted keys for nested sections).

Methods may not import `bench`, so this is the small from-dict they need: unknown keys
and wrongly typed values are errors that name the file and the field.
"""
from __future__ import annotations

import dataclasses
import typing
from pathlib import Path

import yaml


def _coerce(tp, value, where: str):
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, dict):
            raise ValueError(f"{where}: expected a mapping, got {value!r}")
        return from_dict(tp, value, where)
    if tp is float and isinstance(value, (int, float)) and not isinstance(value, bool):
        return float(value)
    if tp is int and isinstance(value, int) and not isinstance(value, bool):
        return value
    if tp in (bool, str) and isinstance(value, tp):
        return value
    if typing.get_origin(tp) in (typing.Union, getattr(__import__("types"), "UnionType", None)):
        if value is None:
            return None
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        return _coerce(args[0], value, where)
    raise ValueError(f"{where}: expected {getattr(tp, '__name__', tp)}, got {value!r}")


def from_dict(cls, data: dict, where: str):
    """Dataclass `cls` from a nested dict; unknown keys are errors."""
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = set(data) - names
    if unknown:
        raise ValueError(f"{where}: unknown field(s) {sorted(unknown)}; known: {sorted(names)}")
    return cls(**{k: _coerce(hints[k], v, f"{where}.{k}") for k, v in data.items()})


def _merge(base: dict, extra: dict) -> dict:
    out = dict(base)
    for k, v in extra.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def load_method_config(cls, source=None, overrides: typing.Sequence[str] = ()):
    """Defaults of `cls` < `source` (an instance of cls, a dict, or a YAML path) <
    overrides like 'stereo.num_planes=32'."""
    if isinstance(source, cls) and not overrides:
        return source
    data = dataclasses.asdict(cls())
    where = cls.__name__
    if isinstance(source, cls):
        data = dataclasses.asdict(source)
    elif isinstance(source, dict):
        data = _merge(data, source)
    elif source is not None:
        path = Path(source)
        where = str(path)
        if not path.exists():
            raise ValueError(f"{path}: config file not found")
        try:
            loaded = yaml.safe_load(path.read_text()) or {}
        except yaml.YAMLError as e:
            raise ValueError(f"{path}: invalid YAML ({e})") from e
        if not isinstance(loaded, dict):
            raise ValueError(f"{path}: top level must be a mapping")
        data = _merge(data, loaded)
    for item in overrides:
        if "=" not in item:
            raise ValueError(f"override {item!r} must look like key=value")
        key, raw = item.split("=", 1)
        d = data
        parts = key.strip().split(".")
        for p in parts[:-1]:
            if not isinstance(d.get(p), dict):
                raise ValueError(f"override {item!r}: {p} is not a section of {cls.__name__}")
            d = d[p]
        d[parts[-1]] = yaml.safe_load(raw)
    return from_dict(cls, data, where)
