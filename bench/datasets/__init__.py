"""Dataset readers: each dataset layout to `geometry.types.Scene`s with lazy frames.

    ds = open_dataset("scannet", root="/data/scannet", split="test", stride=10)
    for scene in ds: ...          # Scene: frame_ids, poses, load_frame(fid) -> Frame, ...
"""
from __future__ import annotations

from pathlib import Path
from typing import Sequence

from bench.datasets.base import (
    Dataset,
    DatasetWarning,
    UP_CHOICES,
    KeyFrameRule,
    ReaderOption,
    SceneFiles,
    describe_key_frames,
    parse_key_frames,
    parse_up,
    safe_scene_name,
)
from bench.datasets.files import DatasetError
from bench.datasets.nerfstudio import NerfstudioReader
from bench.datasets.registry import dataset_names, reader_class, reader_classes
from bench.datasets.scannet import ScanNetReader, SyntheticReader
from bench.datasets.scannet_sens import ScanNetSensReader, SensFile
from bench.datasets.sevenscenes import SevenScenesReader
from bench.datasets.splits import read_scene_list, resolve_split
from bench.datasets.tum import TUMReader

SYNTHETIC_DEFAULT_SPLIT = SyntheticReader.default_split


def default_split(name: str) -> str:
    """The split `run` reads when none is given: `test` of the benchmarks, every scene of one's own captures."""
    return reader_class(name).default_split


def default_key_frames(name: str) -> KeyFrameRule | None:
    """The key-frame rule a dataset is read with unless `--key-frames` says otherwise: the
    ScanNet rule for every real dataset; none for the synthetic rooms, whose generator
    already selects its frames by that rule from a dense path (docs/synthetic.md)."""
    return reader_class(name).key_frame_rule


def reader_options_of(name: str) -> tuple[str, ...]:
    """The keywords (beyond the common ones) that the reader of `name` takes."""
    return tuple(o.name for o in reader_class(name).options)


def open_dataset(name: str, root: str | Path | None = None, split: str | None = None,
                 scenes: Sequence[str] | None = None, stride: int = 1,
                 data_dir: str | Path | None = None, max_frames: int | None = None, missing: str = "error",
                 key_frames: KeyFrameRule | None | str = None, up: str | None = None, **kwargs) -> Dataset:
    """The dataset `name` (a registered reader: `dataset_names()`) at `root`.

    split: a known split name (ScanNet train/val/test; 7-Scenes test = DVMVS's 13
    sequences; synthetic: `<root>/splits/<split>.txt`), `all` (every scene under the
    root) or the path of a scene list; missing: "error" (default) or "warn": scenes of a
    partly downloaded split are one DatasetWarning and the present ones are read;
    scenes: names that select (or narrow the split to) some scenes; stride: every
    stride-th frame of each recording; key_frames: (metres, degrees) keeps a frame once the
    camera moved or turned that much since the last kept one (after the stride), None
    (default) keeps every frame, "default" the dataset's own rule as the harness applies
    it (`default_key_frames`), "0.1,15" / "all" as `--key-frames` spells them; max_frames: at most
    this many frames per scene (after the key-frame selection); up: None (default) checks the
    reader's claim of up against the cameras, or one of UP_CHOICES forces one (`--up`).
    Without `root`, the reader's `default_root` finds one (synthetic: the built-in benchmark
    under `data_dir`, generated on first use; extra kwargs such as `quick` go to it); with it,
    extra kwargs are reader options (a reader's `options`; None = not given), e.g. tum
    `calibration`, nerfstudio `depth_unit` and `gt_mesh`.
    """
    cls = reader_class(name)
    if root is None:
        root, split = cls.default_root(split, data_dir, **kwargs)
        kwargs = {}
    options = {k: v for k, v in kwargs.items() if v is not None and k not in cls.default_root_options}
    unknown = sorted(set(options) - {o.name for o in cls.options})
    if unknown:
        flags = ", ".join("--" + k.replace("_", "-") for k in unknown)
        takers = "; ".join(f"{d}: {', '.join(o.flag for o in c.options)}" for d, c in reader_classes().items()
                           if c.options)
        raise DatasetError(f"dataset {name!r} takes no {flags} (reader options: {takers or 'none'})")
    ds = cls(root, split=split, scenes=scenes, stride=stride, max_frames=max_frames, name=name, missing=missing,
             **options)
    if isinstance(key_frames, str):
        key_frames = cls.key_frame_rule if key_frames == "default" else parse_key_frames(key_frames)
    ds.key_frames = None if key_frames is None else (float(key_frames[0]), float(key_frames[1]))
    ds.up = parse_up(up)
    return ds


__all__ = [
    "UP_CHOICES", "Dataset", "DatasetError", "DatasetWarning", "KeyFrameRule", "NerfstudioReader", "ReaderOption",
    "SceneFiles", "ScanNetReader", "ScanNetSensReader", "SensFile", "SevenScenesReader", "SyntheticReader", "TUMReader",
    "dataset_names", "default_key_frames", "default_split", "describe_key_frames", "open_dataset", "parse_key_frames",
    "parse_up", "reader_class", "reader_classes", "reader_options_of", "read_scene_list", "resolve_split",
    "safe_scene_name",
]
