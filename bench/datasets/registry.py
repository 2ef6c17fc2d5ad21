"""Dataset readers by name: the `reconbench.datasets` entry-point group, as methods are
found through `reconbench.methods` (methods.base). The built-in readers are registered in
pyproject.toml; a third party adds one from its own package (docs/datasets.md, "Add a
reader"). The group is read once for each `sys.path` (a package put on the path later is
found on the next call)."""
from __future__ import annotations

import sys
from functools import lru_cache
from importlib.metadata import entry_points

from bench.datasets.base import Dataset
from bench.datasets.files import DatasetError

ENTRY_POINT_GROUP = "reconbench.datasets"


@lru_cache(maxsize=4)
def _registered(path: tuple[str, ...]) -> dict:
    return {ep.name: ep for ep in sorted(entry_points(group=ENTRY_POINT_GROUP), key=lambda ep: ep.name)}


def registered_readers() -> dict:
    """Entry points by dataset name (not loaded)."""
    return _registered(tuple(sys.path))


def dataset_names() -> tuple[str, ...]:
    """Every registered dataset name, sorted."""
    return tuple(registered_readers())


def reader_class(name: str) -> type[Dataset]:
    """The reader registered as `name`; a DatasetError naming the known ones, or the plug-in's
    import failure, otherwise."""
    eps = registered_readers()
    if name not in eps:
        known = ", ".join(eps) or "none (is reconbench installed? `pip install -e .`)"
        raise DatasetError(f"unknown dataset {name!r}; known: {known}")
    try:
        cls = eps[name].load()
    except Exception as e:  # noqa: BLE001 - a third party's import error, reported as one line
        raise DatasetError(f"dataset {name!r}: its reader {eps[name].value} failed to load "
                           f"({type(e).__name__}: {e})") from None
    if not (isinstance(cls, type) and issubclass(cls, Dataset)):
        raise DatasetError(f"dataset {name!r}: {eps[name].value} is not a bench.datasets.base.Dataset subclass")
    return cls


def reader_classes() -> dict[str, type[Dataset]]:
    """Every reader that loads, by name (one that fails to load is left out: `reader_class`
    names its error when it is asked for)."""
    out = {}
    for name in registered_readers():
        try:
            out[name] = reader_class(name)
        except DatasetError:
            continue
    return out
