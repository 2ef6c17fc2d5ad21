"""The method contract and the registry.

A method takes a `geometry.types.Scene` and returns a `Reconstruction`. It never reads a
dataset's files and never computes a metric. Methods are registered by name in the
entry-point group `reconbench.methods` (this package's own in pyproject.toml), so a
third-party package adds one by declaring

    [project.entry-points."reconbench.methods"]
    my-method = "my_package.module:MyMethod"

and a program that embeds reconbench (or a test) registers one in its own process with
`register_method(name, cls)`, or for a block with `with registered_methods({name: cls}):`.

A name may carry a variant after a colon (`volumefusion:conv3d`): the part before the
colon is looked up and the variant is passed to the constructor.

Every method's config is built the same way (`Method.make_config`): its `config_cls`'s
defaults < its `default_config` YAML (or the `config` it is given instead: an instance, a
dict or a YAML path) < its variant's overrides < `overrides` ('stage2.chunk_voxels=64',
what `reconbench run --set NAME.stage2.chunk_voxels=64` passes).
"""
from __future__ import annotations

import hashlib
import json
from abc import ABC, abstractmethod
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field, is_dataclass
from importlib.metadata import entry_points
from typing import Callable, Iterator, Mapping, Sequence

import numpy as np

from geometry.types import Scene, TSDFVolume
from methods.config import load_config

ENTRY_POINT_GROUP = "reconbench.methods"


@dataclass
class DepthPrediction:
    """A predicted depth map (H x W float32 metres, 0 = invalid) and the 3x3 K of the
    camera it was predicted at (the frame's pose, any resolution)."""

    depth_m: np.ndarray
    K: np.ndarray


REUSED_SECONDS = "reused_seconds"  # Reconstruction.info: work taken from Scene.derived


@dataclass
class Reconstruction:
    """What a method returns for a scene; every part is optional.

    mesh: trimesh.Trimesh in world metres; depths: frame_id -> DepthPrediction;
    tsdf: TSDFVolume in Atlas's convention; label: how the row is named in a leaderboard
    when it differs from the method name (e.g. 'colmap (planesweep)'); info: free-form
    facts worth recording (which stereo ran, how many points, warnings; `empty_reason`: why
    the mesh is empty, which an empty row then says); depth_from: what
    the leaderboard's 2D columns score, "own" (its depths) or "mesh" (depth rendered
    from its mesh; its depths are then still scored, as the row's own_* columns, e.g.
    VolumeFusion's stage-1 depth before fusion); None: its depths when it has any.
    `info[REUSED_SECONDS]`: the seconds of work it took from another method's identical
    computation on the same scene object (Scene.derived); the runner adds them to its
    row's seconds, so that s/scene stays each method's own cost whatever ran before it.
    """

    mesh: object | None = None
    depths: dict[str, DepthPrediction] = field(default_factory=dict)
    tsdf: TSDFVolume | None = None
    label: str | None = None
    info: dict = field(default_factory=dict)
    depth_from: str | None = None


class Method(ABC):
    """Base of every method.

    Subclasses set `name`, `description` and `config_cls` (a dataclass; `default_config`
    names a shipped YAML when the method's defaults are not its dataclass's), take
    `(variant=None, device="cpu", checkpoint=None, config=None, overrides=())` in their
    constructor, and implement `reconstruct`. The config feeds `config_hash`, which decides
    whether cached results are still valid.
    """

    name: str = ""
    description: str = ""
    needs_cuda: bool = False
    variant_names: tuple[str, ...] = ()  # what `name:variant` accepts (listed by `reconbench methods`; others are refused)
    config_cls: type | None = None  # the typed config (a dataclass)
    default_config: str | None = None  # a shipped YAML (methods/configs/) over config_cls's defaults
    # learned methods take `precision` (methods.precision: auto | fp32 | bf16 | fp16) and set
    # this to the resolved one; it is part of the cache key
    takes_precision: bool = False
    precision: str | None = None
    takes_checkpoint: bool = True  # False: `--checkpoint` for it is refused (it has no weights)
    # the training tasks that make its checkpoints: {task name: "module:Class"} (a
    # bench.training.TrainTask, imported only when `reconbench train --method NAME` runs it)
    training_tasks: dict[str, str] = {}

    def __init__(self, variant: str | None = None, device: str = "cpu", checkpoint: str | None = None, config=None,
                 overrides: Sequence[str] = ()):
        self.check_variant(variant)
        self.variant = variant
        self.device = device
        self.checkpoint = checkpoint
        self.config = self.make_config(config, overrides)

    @classmethod
    def check_variant(cls, variant: str | None) -> None:
        if variant is None or variant in cls.variant_names:
            return
        if not cls.variant_names:
            raise ValueError(f"{cls.name} has no variants (got {variant!r})")
        raise ValueError(f"{cls.name}: unknown variant {variant!r}; known: {', '.join(cls.variant_names)}")

    def config_source(self, config):
        """What the overrides apply on: `config` when given, else `default_config` (None:
        the dataclass defaults). Learned methods fall back to their checkpoint's config."""
        return config if config is not None else self.default_config

    def variant_overrides(self) -> tuple[str, ...]:
        """'key=value' overrides that make the variant (before the caller's own)."""
        return ()

    def make_config(self, config=None, overrides: Sequence[str] = ()):
        """config_cls's defaults < config_source(config) < variant_overrides() < overrides."""
        if self.config_cls is None:  # a third party's method that builds its own
            if overrides:
                raise ValueError(f"{self.name} has no config_cls: overrides {list(overrides)} cannot apply")
            return config
        return load_config(self.config_cls, self.config_source(config), (*self.variant_overrides(), *overrides))

    @classmethod
    def availability(cls, device: str = "cpu") -> tuple[bool, str]:
        """(can it run here, why not). Checked before a run starts, never mid-run."""
        if cls.needs_cuda and not device.startswith("cuda"):
            return False, "needs CUDA (--device cuda)"
        return True, ""

    @property
    def display_name(self) -> str:
        return f"{self.name}:{self.variant}" if self.variant else self.name

    def config_dict(self) -> dict:
        cfg = self.config
        if cfg is None:
            cfg = {}
        elif is_dataclass(cfg):
            cfg = asdict(cfg)
        out = {"method": self.display_name, "config": cfg, "checkpoint": self._checkpoint_digest()}
        if self.precision is not None:
            out["precision"] = self.precision
        return out

    def _checkpoint_digest(self) -> str | None:
        if not self.checkpoint:
            return None
        h = hashlib.sha256()
        with open(self.checkpoint, "rb") as f:
            for chunk in iter(lambda: f.read(1 << 20), b""):
                h.update(chunk)
        return h.hexdigest()[:16]

    def config_hash(self) -> str:
        blob = json.dumps(self.config_dict(), sort_keys=True, default=str)
        return hashlib.sha256(blob.encode()).hexdigest()[:16]

    @abstractmethod
    def reconstruct(self, scene: Scene, progress: bool = False) -> Reconstruction:
        """Reconstruct a scene from its posed colour frames (GT depth is off limits,
        except for oracles, which say so in their description)."""


# methods registered in this process (register_method, registered_methods), over the
# installed entry points; `_only_registered`: the installed ones are hidden
_registered: dict[str, type[Method]] = {}
_only_registered = False


def _check_registration(name: str, cls) -> None:
    if not isinstance(name, str) or not name or ":" in name:
        raise ValueError(f"a method name is a non-empty string without ':' (the variant separator), got {name!r}")
    if not (isinstance(cls, type) and issubclass(cls, Method)):
        raise TypeError(f"method {name!r}: {cls!r} is not a subclass of methods.base.Method")


def register_method(name: str, cls: type[Method]) -> None:
    """Make `cls` the method `name` for the rest of this process, as if it were installed
    under the entry-point group (it hides an installed method of that name). For a program
    that embeds reconbench, or a notebook; a test uses `registered_methods`, which undoes
    itself. In-process only: a method another process must find is declared as an entry point."""
    _check_registration(name, cls)
    _registered[name] = cls


@contextmanager
def registered_methods(methods: Mapping[str, type[Method]], only: bool = False) -> Iterator[None]:
    """Within the block, `methods` ({name: Method subclass}) are registered as by
    `register_method`; only=True hides every other method, installed or registered
    before. The registry is as it was after the block."""
    global _registered, _only_registered
    for name, cls in methods.items():
        _check_registration(name, cls)
    saved = _registered, _only_registered
    _registered = {**({} if only else _registered), **methods}
    _only_registered = _only_registered or only
    try:
        yield
    finally:
        _registered, _only_registered = saved


def _registry() -> dict[str, Callable[[], type[Method]]]:
    """name -> a loader of its class: the installed entry points, then this process's registrations."""
    out: dict[str, Callable[[], type[Method]]] = {}
    if not _only_registered:
        out.update({ep.name: ep.load for ep in entry_points(group=ENTRY_POINT_GROUP)})
    out.update({name: (lambda cls=cls: cls) for name, cls in _registered.items()})
    return out


def available_methods() -> dict[str, type[Method] | Exception]:
    """Every registered method class by name. A plug-in that fails to import maps to its
    exception, so that one broken package is reported rather than hiding the others."""
    out: dict[str, type[Method] | Exception] = {}
    for name, load in sorted(_registry().items()):
        try:
            out[name] = load()
        except Exception as e:  # noqa: BLE001 - a third party's import error, reported
            out[name] = e
    return out


def split_name(name: str) -> tuple[str, str | None]:
    base, _, variant = name.partition(":")
    return base, (variant or None)


def load_method(name: str, **kwargs) -> Method:
    """Instantiate a method by registered name, e.g. 'planesweep-tsdf' or 'volumefusion:conv3d'."""
    base, variant = split_name(name)
    registry = _registry()
    if base not in registry:
        known = ", ".join(sorted(registry)) or "none (is reconbench installed? `pip install -e .`)"
        raise KeyError(f"unknown method {name!r}; registered methods: {known}")
    cls = registry[base]()
    return cls(variant=variant, **kwargs)
