"""Scene lists: the split files shipped with the package, lists given by path, and the
selection of scenes from what a root holds (`--split`, `--scenes`). `--split all` is
every scene found under the root. A name may end in a frame range, `ID@START-END`: the
frames at positions START..END-1 of that recording (before the stride), so that one
sequence can give a training part and a held-out block (`7scenes` `redkitchen-train` /
`redkitchen-val`)."""
from __future__ import annotations

import warnings
from importlib import resources
from pathlib import Path
from typing import Sequence

from bench.datasets.base import DatasetWarning, split_frame_range
from bench.datasets.files import DatasetError

ALL_SCENES = "all"  # the split name meaning every scene under the root
MISSING = ("error", "warn")  # what a split naming scenes absent from the root does

# split name -> file in bench/splits/ (package data)
SHIPPED_SPLITS: dict[str, dict[str, str]] = {
    "scannet": {s: f"scannetv2_{s}.txt" for s in ("train", "val", "test")},
    "scannet-sens": {s: f"scannetv2_{s}.txt" for s in ("train", "val", "test")},
    # the 13 test sequences of DeepVideoMVS and SimpleRecon; redkitchen seq-01 (a training
    # sequence of 7-Scenes) split into a training part and a held-out block of its frames
    "7scenes": {"test": "7scenes_dvmvs_test.txt", "redkitchen-train": "7scenes_redkitchen_train.txt",
                "redkitchen-val": "7scenes_redkitchen_val.txt"},
}

def read_scene_list(path: str | Path, who: str = "splits") -> list[str]:
    """Scene names in a text file, one a line; blank lines and `#` comments ignored."""
    path = Path(path)
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise DatasetError(f"{who}: split file {path} is missing") from None
    except (OSError, UnicodeDecodeError) as e:
        raise DatasetError(f"{who}: cannot read split file {path} ({e})") from None
    names = [line.split("#", 1)[0].strip() for line in text.splitlines()]
    names = [n for n in names if n]
    if not names:
        raise DatasetError(f"{who}: split file {path} lists no scenes")
    return names


def shipped_split_path(dataset: str, split: str) -> Path | None:
    """The packaged file of a named split, or None if the dataset has no such split."""
    fname = SHIPPED_SPLITS.get(dataset, {}).get(split)
    if fname is None:
        return None
    return Path(str(resources.files("bench") / "splits" / fname))


def resolve_split(dataset: str, split: str | Path | None, root: Path | None = None, who: str = "splits") -> list[str] | None:
    """The scene list a `--split` value names: a known split of `dataset` (ScanNet:
    train/val/test; 7-Scenes: test; synthetic: `<root>/splits/<split>.txt`) or a path to
    a text file. None when no split is given, or `all` (every scene under the root)."""
    if split is None or str(split) == ALL_SCENES:
        return None
    split_s = str(split)
    p = Path(split_s).expanduser()
    if p.suffix == ".txt" or "/" in split_s or p.is_file():
        return read_scene_list(p, who)
    if dataset == "synthetic":
        if root is None:
            raise DatasetError(f"{who}: split {split_s!r} of the synthetic benchmark needs its root")
        f = Path(root) / "splits" / f"{split_s}.txt"
        if not f.is_file():
            known = sorted(q.stem for q in (Path(root) / "splits").glob("*.txt"))
            raise DatasetError(f"{who}: no split {split_s!r} under {root}/splits (found: {', '.join(known) or 'none'})")
        return read_scene_list(f, who)
    f = shipped_split_path(dataset, split_s)
    if f is None:
        known = sorted(SHIPPED_SPLITS.get(dataset, {}))
        raise DatasetError(
            f"{who}: unknown split {split_s!r} for dataset {dataset!r} (known: {', '.join(known) or 'none'}; "
            f"or {ALL_SCENES!r} for every scene under the root, or the path of a text file with one scene name a line)"
        )
    return read_scene_list(f, who)


def _listing(names: Sequence[str], n: int = 5) -> str:
    shown = ", ".join(names[:n])
    return shown + (f" ... ({len(names)} in all)" if len(names) > n else "")


def select_scenes(who: str, available: Sequence[str], where: str, split_names: Sequence[str] | None = None,
                  split_label: str | None = None, scenes: Sequence[str] | None = None,
                  aliases: dict[str, str] | None = None, missing: str = "error") -> list[str]:
    """The scene ids to read, in the order asked for.

    available: scene ids found under the root (`where` describes the folders searched);
    split_names: the split's list, if any (None: every scene found); scenes: names picked
    by the user, narrowing the split; aliases: other spellings -> id (7-Scenes
    `chess__seq-01` -> `chess/seq-01`). Names missing from the root raise one error
    listing the first few; with missing="warn", scenes of a partly downloaded split are
    one DatasetWarning naming the missing ones and the present ones are read (scenes named
    by `scenes`, and a split none of whose scenes is there, are still an error).
    """
    if missing not in MISSING:
        raise ValueError(f"missing must be one of {MISSING}, got {missing!r}")
    aliases = dict(aliases or {})

    def norm(name: str) -> str:  # an alias may carry a frame range: `chess__seq-01@0-100`
        base, frames = split_frame_range(name)
        return aliases.get(base, base) + ("" if frames is None else f"@{frames[0]}-{frames[1]}")

    label = f"of split {split_label!r}" if split_label else ""
    if split_label == ALL_SCENES:
        split_names, label = None, ""
    if scenes:
        wanted = [norm(s) for s in scenes]
        if split_names is not None:
            in_split = {norm(s) for s in split_names}
            outside = [s for s in wanted if s not in in_split]
            if outside:
                raise DatasetError(f"{who}: scenes {_listing(outside)} are not {label or 'in the split'}")
    elif split_names is not None:
        wanted = [norm(s) for s in split_names]
    else:
        wanted = sorted(available)
        if not wanted:
            raise DatasetError(f"{who}: no scenes found in {where}")
    wanted = list(dict.fromkeys(wanted))  # drop repeats, keep order
    have = set(available)
    absent = [s for s in wanted if split_frame_range(s)[0] not in have]
    if absent:
        found = f"found {len(have)}: {_listing(sorted(have))}" if have else "found none"
        what = f"{len(absent)} of {len(wanted)} scenes {label + ' ' if label else ''}are not in {where}"
        partial = len(absent) < len(wanted)
        if partial and missing == "warn" and split_names is not None and not scenes:
            warnings.warn(f"{who}: {what} (missing: {_listing(absent, 10)}); reading the "
                          f"{len(wanted) - len(absent)} present", DatasetWarning, stacklevel=3)
            return [s for s in wanted if split_frame_range(s)[0] in have]
        hint = ""
        if split_names is not None and not scenes:
            hint = (f"; pick the present ones with --scenes, or give --split {ALL_SCENES} for every scene under the root"
                    if partial else
                    f"; none of the split is there: check --root, or give --split {ALL_SCENES} to read every scene "
                    "under the root (or --split FILE with a list of scenes)")
        raise DatasetError(f"{who}: {what} (missing: {_listing(absent)}; {found}){hint}")
    return wanted
