"""Typed configuration: dataclasses filled from YAML, then from command-line overrides.

Override order (later wins): the dataclass defaults < the YAML file (or a dict, or an
instance) < `key=value` pairs (`--set a.b=value` on the CLI). YAML is read with
`yaml.safe_load`: a config from a stranger never runs code. It lives in methods/ because
methods load their own configs and may not import bench/; the harness uses it too.

The shipped YAML files are package data of `methods` (methods/configs/, read through
importlib.resources, so an installed wheel has them as an editable install does). Each
holds only what differs from its dataclass's defaults: a value has one home.
"""
from __future__ import annotations

import dataclasses
import types
import typing
from importlib.resources import files
from pathlib import Path

import yaml

if typing.TYPE_CHECKING:
    from importlib.abc import Traversable

CONFIG_PACKAGE = "methods"  # the shipped configs are its package data, under configs/


class ConfigError(ValueError):
    pass


def shipped_configs() -> Traversable:
    """The folder of the shipped YAML configs (methods/configs/, in a wheel or a clone)."""
    return files(CONFIG_PACKAGE) / "configs"


def shipped_config_names() -> list[str]:
    """Every shipped config by the name `--config` takes ('volumefusion/cpu.yaml', ...)."""
    out = []

    def walk(folder: Traversable, prefix: str) -> None:
        for item in folder.iterdir():
            if item.is_dir():
                walk(item, f"{prefix}{item.name}/")
            elif item.name.endswith(".yaml"):
                out.append(prefix + item.name)

    walk(shipped_configs(), "")
    return sorted(out)


def resolve_config_path(path: str | Path) -> Path | Traversable:
    """A config given by path, or by name relative to the shipped configs
    ('volumefusion/cpu.yaml')."""
    p = Path(path)
    if p.exists():
        return p
    q = shipped_configs().joinpath(*p.parts)
    if q.is_file():
        return q
    raise ConfigError(f"config file not found: {path} (looked here and among the shipped configs: "
                      f"{', '.join(shipped_config_names())})")


def _coerce(tp, value, where: str):
    origin = typing.get_origin(tp)
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, dict):
            raise ConfigError(f"{where}: expected a mapping, got {value!r}")
        return from_dict(tp, value, where)
    if origin is typing.Union or origin is types.UnionType:
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        if value is None:
            return None
        for arg in args[:-1]:  # the first type the value fits
            try:
                return _coerce(arg, value, where)
            except ConfigError:
                pass
        return _coerce(args[-1], value, where)
    if origin in (list, tuple):
        args = typing.get_args(tp)
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{where}: expected a list, got {value!r}")
        item = args[0] if args else typing.Any
        out = [_coerce(item, v, where) for v in value]
        return tuple(out) if origin is tuple else out
    if tp is float and isinstance(value, (int, float)) and not isinstance(value, bool):
        return float(value)
    if tp is int and isinstance(value, int) and not isinstance(value, bool):
        return value
    if tp is bool and isinstance(value, bool):
        return value
    if tp is str and isinstance(value, str):
        return value
    if tp in (typing.Any, dict) or origin is dict:
        return value
    raise ConfigError(f"{where}: expected {getattr(tp, '__name__', tp)}, got {value!r}")


def from_dict(cls, data: dict, where: str = "config"):
    """Build dataclass `cls` from a (nested) dict, rejecting unknown keys."""
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = set(data) - names
    if unknown:
        raise ConfigError(f"{where}: unknown field(s) {sorted(unknown)}; known: {sorted(names)}")
    kwargs = {}
    for f in dataclasses.fields(cls):
        if f.name in data:
            kwargs[f.name] = _coerce(hints[f.name], data[f.name], f"{where}.{f.name}")
    try:
        return cls(**kwargs)
    except ConfigError:
        raise
    except (ValueError, TypeError) as e:  # a dataclass's own checks (__post_init__)
        raise ConfigError(f"{where}: {e}") from None


def _set_dotted(d: dict, key: str, value) -> None:
    parts = key.split(".")
    for p in parts[:-1]:
        d = d.setdefault(p, {})
        if not isinstance(d, dict):
            raise ConfigError(f"override {key}: {p} is not a section")
    d[parts[-1]] = value


def _merge(base: dict, extra: dict) -> dict:
    out = dict(base)
    for k, v in extra.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def read_config_file(path: str | Path | Traversable) -> dict:
    """The mapping a YAML config file holds (a path, or a shipped config's name)."""
    p = resolve_config_path(path) if isinstance(path, (str, Path)) else path
    try:
        loaded = yaml.safe_load(p.read_text()) or {}
    except yaml.YAMLError as e:
        raise ConfigError(f"{p}: invalid YAML ({' '.join(str(e).split())})") from None
    if not isinstance(loaded, dict):
        raise ConfigError(f"{p}: top level must be a mapping")
    return loaded


def merge_config(base: dict, extra: dict) -> dict:
    """`extra` over `base`, section by section (nested mappings merge, the rest replaces)."""
    return _merge(base, extra)


def upgraded(cls, data: dict) -> dict:
    """`data` in `cls`'s own layout: `cls.upgrade(data)` where the class declares one (a
    config whose layout changed reads the dicts of its old one: saved checkpoints, YAML
    files, overrides), else `data` itself."""
    upgrade = getattr(cls, "upgrade", None)
    return upgrade(data) if upgrade is not None else data


def load_config(cls, path=None, overrides: typing.Sequence[str] = (), where: str | None = None):
    """Defaults of `cls` < `path` (a YAML path or the name of a shipped config, a dict, an
    instance of cls, or of another config dataclass with fields cls knows) < overrides
    like 'stage1.depth_planes=32', read through `upgraded` (a class's old layout still
    loads). Errors name `where` (default: the file, else the class)."""
    data = dataclasses.asdict(cls())
    source = cls.__name__
    if isinstance(path, cls):
        if not overrides:
            return path
        data = dataclasses.asdict(path)
    elif isinstance(path, dict):
        data = _merge(data, path)
    elif dataclasses.is_dataclass(path) and not isinstance(path, type):  # another class's config, same fields
        data = _merge(data, dataclasses.asdict(path))
    elif path is not None:
        p = resolve_config_path(path)
        source = str(p)
        data = _merge(data, read_config_file(p))
    data = upgraded(cls, data)  # each layer in the class's layout before the next lands on it
    for item in overrides:
        if "=" not in item:
            raise ConfigError(f"override {item!r} must look like key=value")
        key, raw = item.split("=", 1)
        try:
            value = yaml.safe_load(raw)
        except yaml.YAMLError as e:
            raise ConfigError(f"override {item!r}: {raw!r} is not a value ({' '.join(str(e).split())})") from None
        _set_dotted(data, key.strip(), value)
        data = upgraded(cls, data)
    return from_dict(cls, data, where=where or source)


# A config field says where its default comes from, in the field itself: `paper(value, "where
# the paper gives it")` or `ours(value, "why")`; `field_label` reads it back (tests/test_paper_config.py).
LABEL_KEY = "label"


def _labelled(source: str, default, note: str, factory) -> dataclasses.Field:
    if not note:
        raise ValueError(f"a {source}(...) field needs a note: where the paper gives it, or why it is ours")
    metadata = {LABEL_KEY: (source, note)}
    if factory is not dataclasses.MISSING:
        return dataclasses.field(default_factory=factory, metadata=metadata)
    return dataclasses.field(default=default, metadata=metadata)


def paper(default=dataclasses.MISSING, note: str = "", *, factory=dataclasses.MISSING) -> dataclasses.Field:
    """A field whose default is the paper's value; `note` says where the paper gives it."""
    return _labelled("paper", default, note, factory)


def ours(default=dataclasses.MISSING, note: str = "", *, factory=dataclasses.MISSING) -> dataclasses.Field:
    """A field whose default the paper does not give; `note` says why it is what it is."""
    return _labelled("ours", default, note, factory)


def field_label(f: dataclasses.Field) -> tuple[str, str] | None:
    """('paper' or 'ours', its note) of a field made by `paper` / `ours`; None for another field."""
    return f.metadata.get(LABEL_KEY)
