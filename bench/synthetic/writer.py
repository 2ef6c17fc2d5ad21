"""The synthetic benchmark on disk, in ScanNet's exported layout, so the ScanNet reader
serves it too:

    <root>/VERSION                              generator version + config (JSON)
    <root>/splits/{train,val,test}.txt          scene names, one a line
    <root>/scans/<scene>/color/<i>.jpg          colour, color_hw
    <root>/scans/<scene>/depth/<i>.png          uint16 millimetres, depth_hw (0 = invalid)
    <root>/scans/<scene>/pose/<i>.txt           4x4 cam_to_world
    <root>/scans/<scene>/intrinsic/intrinsic_{color,depth}.txt   4x4, K top-left
    <root>/scans/<scene>/intrinsic/extrinsic_{color,depth}.txt   4x4 identity
    <root>/scans/<scene>/<scene>.txt            ScanNet metadata (colorHeight = ... )
    <root>/scans/<scene>/<scene>_vh_clean_2.ply GT mesh (observed surfaces only)

A scene is written into a hidden temporary folder and renamed when complete, so a crash
never leaves half a scene that looks done; the next generation removes the temporary
folders a killed one left (`remove_stale_tmp`).
"""
from __future__ import annotations

import dataclasses
import json
import os
import shutil
import socket
import tempfile
import time
from pathlib import Path

import numpy as np
from PIL import Image
from tqdm import tqdm

from bench.synthetic.config import (
    LATER_FIELDS, QUICK_CONFIG, SyntheticConfig, check_split, load_synthetic_config, scene_name, scene_seed,
)
from bench.synthetic.scene import scene_recipe
from geometry.files import atomic_write_text

GENERATOR_VERSION = "2"  # bump whenever the generator's output changes


def default_data_dir() -> Path:
    """$RECONBENCH_DATA, else ~/.cache/reconbench."""
    env = os.environ.get("RECONBENCH_DATA")
    return Path(env).expanduser() if env else Path.home() / ".cache" / "reconbench"


def _matrix(M: np.ndarray, decimals: int = 9) -> str:
    return "\n".join(" ".join(f"{x:.{decimals}f}" for x in row) for row in M) + "\n"


def _intrinsic4(K: np.ndarray) -> np.ndarray:
    M = np.eye(4)
    M[:3, :3] = K
    return M


def _metadata(name: str, recipe) -> str:
    (hc, wc), (hd, wd) = recipe.color_hw, recipe.depth_hw
    Kc, Kd = recipe.K_color, recipe.K_depth
    n = len(recipe.poses)
    rows = {
        "axisAlignment": " ".join(f"{x:g}" for x in np.eye(4).ravel()),
        "colorHeight": hc,
        "colorWidth": wc,
        "depthHeight": hd,
        "depthWidth": wd,
        "depthShift": 1000,
        "fx_color": f"{Kc[0, 0]:.6f}",
        "fy_color": f"{Kc[1, 1]:.6f}",
        "mx_color": f"{Kc[0, 2]:.6f}",
        "my_color": f"{Kc[1, 2]:.6f}",
        "fx_depth": f"{Kd[0, 0]:.6f}",
        "fy_depth": f"{Kd[1, 1]:.6f}",
        "mx_depth": f"{Kd[0, 2]:.6f}",
        "my_depth": f"{Kd[1, 2]:.6f}",
        "numColorFrames": n,
        "numDepthFrames": n,
        "sceneType": f"synthetic-{recipe.room.plan.kind}",
        "syntheticSeed": recipe.seed,
    }
    for key, value in recipe.draws.items():  # the scene's own spacing, camera, depth model (scene_draws)
        rows["synthetic" + "".join(part.title() for part in key.split("_"))] = f"{value:.6g}" if isinstance(value, float) else value
    return "".join(f"{k} = {v}\n" for k, v in rows.items())


_HOST = socket.gethostname().replace(".", "_")
_WRITER = f"{_HOST}-{os.getpid()}"  # in a temp folder's name: who is writing it
STALE_TMP_S = 3600.0  # a temp folder of unknown writer untouched this long is a killed generation's


def _tmp_is_stale(path: Path) -> bool:
    """A hidden `.<scene>.<host>-<pid>.XXXX.tmp` folder whose writer (on this host) is gone,
    or one whose writer cannot be told that nothing has touched for STALE_TMP_S."""
    parts = path.name.split(".")
    writer = parts[-3] if len(parts) >= 5 else ""
    host, _, pid = writer.rpartition("-")
    if host == _HOST and pid.isdigit():
        if int(pid) == os.getpid():
            return False
        try:
            os.kill(int(pid), 0)
        except ProcessLookupError:
            return True
        except PermissionError:
            return False
        return False
    try:
        newest = max([path.stat().st_mtime] + [p.stat().st_mtime for p in path.rglob("*")])
    except OSError:
        return False
    return time.time() - newest > STALE_TMP_S


def remove_stale_tmp(scans_dir: str | Path) -> list[Path]:
    """Remove the temp scene folders a killed generation left in `scans_dir`; a live
    writer's are kept. Returns what was removed."""
    removed = []
    for p in Path(scans_dir).glob(".*.tmp"):
        if p.is_dir() and _tmp_is_stale(p):
            shutil.rmtree(p, ignore_errors=True)
            removed.append(p)
    return removed


def write_scene(scans_dir: str | Path, name: str, seed: int, cfg: SyntheticConfig, kind: str | None = None) -> Path:
    """Render scene `seed` and write it as `scans_dir/name` (atomically); returns its folder.
    A scene folder that already exists is complete and is left as it is."""
    scans_dir = Path(scans_dir)
    final = scans_dir / name
    if final.is_dir():
        return final
    scans_dir.mkdir(parents=True, exist_ok=True)
    remove_stale_tmp(scans_dir)
    tmp = Path(tempfile.mkdtemp(dir=scans_dir, prefix=f".{name}.{_WRITER}.", suffix=".tmp"))
    try:
        recipe = scene_recipe(seed, cfg, kind)
        for sub in ("color", "depth", "pose", "intrinsic"):
            (tmp / sub).mkdir()
        for i, color, depth in recipe.frames():
            Image.fromarray(color).save(tmp / "color" / f"{i}.jpg", quality=cfg.jpeg_quality)
            mm = np.clip(np.rint(depth * 1000.0), 0, np.iinfo(np.uint16).max).astype(np.uint16)
            Image.fromarray(mm).save(tmp / "depth" / f"{i}.png")
            (tmp / "pose" / f"{i}.txt").write_text(_matrix(recipe.poses[i], cfg.pose_decimals))
        (tmp / "intrinsic" / "intrinsic_color.txt").write_text(_matrix(_intrinsic4(recipe.K_color)))
        (tmp / "intrinsic" / "intrinsic_depth.txt").write_text(_matrix(_intrinsic4(recipe.K_depth)))
        for cam in ("color", "depth"):
            (tmp / "intrinsic" / f"extrinsic_{cam}.txt").write_text(_matrix(np.eye(4)))
        (tmp / f"{name}.txt").write_text(_metadata(name, recipe))
        recipe.gt_mesh().export(tmp / f"{name}_vh_clean_2.ply")
        try:
            os.rename(tmp, final)
        except OSError:
            if not final.is_dir():  # not a concurrent writer's finished copy: a real error
                raise
            shutil.rmtree(tmp, ignore_errors=True)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return final


# Scene i of a split depends on the seed and the settings, never on how many scenes the
# split has: the counts stay out of VERSION, so growing a split only renders the new scenes.
SCENE_COUNT_FIELDS = tuple(f"{split}_scenes" for split in ("train", "val", "test"))


def version_text(cfg: SyntheticConfig) -> str:
    settings = {
        k: v for k, v in dataclasses.asdict(cfg).items()
        if k not in SCENE_COUNT_FIELDS and not (k in LATER_FIELDS and v == LATER_FIELDS[k])
    }
    return json.dumps({"generator": GENERATOR_VERSION, "config": settings}, sort_keys=True) + "\n"


def _check_version(root: Path, cfg: SyntheticConfig, regenerate: bool) -> None:
    """Make `root` hold data of this generator version and config: write VERSION into a
    new root; an old one is removed (regenerate) or refused with a clear error."""
    version = root / "VERSION"
    want = version_text(cfg)
    if version.exists():
        if version.read_text() == want:
            return
        if not regenerate:
            raise ValueError(
                f"{root}: holds synthetic data of another generator version or config "
                f"({version} differs); delete the folder or choose another --out"
            )
        stale = root.with_name(f".{root.name}.stale-{os.getpid()}")
        os.rename(root, stale)
        shutil.rmtree(stale, ignore_errors=True)
    elif root.exists() and any(root.iterdir()):
        raise ValueError(f"{root}: exists, is not empty and has no VERSION file: not a synthetic benchmark folder")
    root.mkdir(parents=True, exist_ok=True)
    atomic_write_text(version, want)


def default_workers() -> int:
    """Processes for generating a split: the CPU cores, at most 4."""
    return max(1, min(4, os.cpu_count() or 1))


def generate_split(
    root: str | Path, split: str, cfg: SyntheticConfig, progress: bool = True, regenerate: bool = False, workers: int = 1
) -> Path:
    """Write every scene of `split` missing under root, then `root/splits/<split>.txt`.

    Scene i has seed scene_seed(cfg.seed, split, i) and kind cfg.kinds[i % len(kinds)];
    `workers` > 1 renders scenes in that many processes (the output is the same)."""
    check_split(split)
    root = Path(root)
    _check_version(root, cfg, regenerate)
    names = [scene_name(split, i) for i in range(cfg.scenes(split))]
    todo = [i for i, n in enumerate(names) if not (root / "scans" / n).is_dir()]
    jobs = [(root / "scans", names[i], scene_seed(cfg.seed, split, i), cfg, cfg.kinds[i % len(cfg.kinds)]) for i in todo]
    bar = tqdm(total=len(jobs), desc=f"synthetic {split}", unit="scene", disable=not progress or not jobs)
    if workers > 1 and len(jobs) > 1:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor, as_completed

        ctx = multiprocessing.get_context("spawn")  # no fork of a process holding Open3D's threads
        with ProcessPoolExecutor(min(workers, len(jobs)), mp_context=ctx) as pool:
            for future in as_completed([pool.submit(write_scene, *job) for job in jobs]):
                bar.set_postfix_str(future.result().name)
                bar.update()
    else:
        for job in jobs:
            bar.set_postfix_str(job[1])
            write_scene(*job)
            bar.update()
    bar.close()
    atomic_write_text(root / "splits" / f"{split}.txt", "".join(n + "\n" for n in names))
    return root


def data_folder(config: str | Path | None = None) -> str:
    """The folder under the data dir that a config's benchmark lives in: `synthetic` for
    the defaults, `synthetic-<name>` for a config file (synthetic/quick.yaml:
    synthetic-quick), so that data of two configs never mix."""
    return "synthetic" if config is None else f"synthetic-{Path(config).stem}"


def ensure_split(
    split: str, data_dir: str | Path | None = None, quick: bool = False, progress: bool = True, workers: int | None = None,
    config: str | Path | None = None,
) -> Path:
    """The root of the built-in synthetic benchmark (`<data_dir>/synthetic`), of its quick
    variant or of the benchmark a config file describes (a path or a shipped name such as
    synthetic/wide.yaml; `data_folder`), generating `split` on first use (in `workers`
    processes, default one per core up to 4) and reusing it after. Data of an older
    generator version or config is regenerated."""
    check_split(split)
    if quick and config is not None:
        raise ValueError("ensure_split: give quick or config, not both")
    base = Path(data_dir).expanduser() if data_dir is not None else default_data_dir()
    root = base / data_folder(QUICK_CONFIG if quick else config)
    cfg = load_synthetic_config(quick=quick) if config is None else load_synthetic_config(path=config)
    split_file = root / "splits" / f"{split}.txt"
    version = root / "VERSION"
    if split_file.exists() and version.exists() and version.read_text() == version_text(cfg):
        names = split_file.read_text().split()
        if len(names) == cfg.scenes(split) and all((root / "scans" / n).is_dir() for n in names):
            return root
    n = default_workers() if workers is None else workers
    return generate_split(root, split, cfg, progress=progress, regenerate=True, workers=n)
