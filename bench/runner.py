"""The run loop: scenes x methods -> reconstruct (timed, memory sampled) -> evaluate ->
artefacts and one row per scene under OUT/<method>/<scene>/.

A scene whose metrics.json holds an ok row made with the same cache key is skipped, so a
rerun resumes after a crash. The key covers everything that changes a row (`cache_key`):
the method (name, config, checkpoint digest, a hash of its code), the dataset root and a
fingerprint of the frames used, the evaluation settings and the evaluation code.
A method raising on a scene (or calling sys.exit), returning something that is not a
Reconstruction or an empty mesh, and a scene or GT mesh that cannot be read, each become
that scene's failed row with its message; the run goes on.
"""
from __future__ import annotations

import hashlib
import json
import os
import sys
import threading
import time
import traceback
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
from tqdm.auto import tqdm

from bench.evaluate import EvalConfig, eval_frame_indices, evaluate
from bench.datasets.base import safe_scene_name
from bench.results import SceneResult, preview_is_current, read_json, save_preview

PREVIEW_FRAMES = 3  # frames of each scene kept for the reports' pictures


class PeakMemory:
    """Peak resident memory growth (MB) of this process while the block runs, sampled from
    /proc/self/statm by a thread (resource.getrusage only knows the lifetime peak); on
    CUDA also torch's peak allocated GPU memory."""

    def __init__(self, device: str = "cpu", interval_s: float = 0.01):
        self.device = device
        self.interval_s = interval_s
        self.peak_mb = float("nan")
        self.gpu_peak_mb = float("nan")
        self._page = os.sysconf("SC_PAGE_SIZE") if hasattr(os, "sysconf") else 4096

    def _rss_mb(self) -> float:
        try:
            with open("/proc/self/statm") as f:
                return int(f.read().split()[1]) * self._page / 2**20
        except (OSError, ValueError, IndexError):
            import resource

            return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # KiB on Linux

    def _sample(self):
        while not self._stop.wait(self.interval_s):
            self._max = max(self._max, self._rss_mb())

    def __enter__(self):
        self._base = self._rss_mb()
        self._max = self._base
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._sample, daemon=True)
        self._thread.start()
        if self.device.startswith("cuda"):
            import torch

            torch.cuda.reset_peak_memory_stats(self.device)
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join()
        self._max = max(self._max, self._rss_mb())
        self.peak_mb = self._max - self._base
        if self.device.startswith("cuda"):
            import torch

            self.gpu_peak_mb = torch.cuda.max_memory_allocated(self.device) / 2**20
        return False


@dataclass
class RunSummary:
    rows: list[dict] = field(default_factory=list)
    ran: int = 0
    skipped: int = 0
    failed: int = 0


def parse_shard(text: str | None) -> tuple[int, int]:
    """'K/N' (1-based) -> (K, N); None -> (1, 1)."""
    if not text:
        return 1, 1
    try:
        k, n = (int(x) for x in text.split("/"))
    except ValueError:
        raise ValueError(f"--shard must look like K/N (e.g. 2/4), got {text!r}") from None
    if not (n >= 1 and 1 <= k <= n):
        raise ValueError(f"--shard {text}: need 1 <= K <= N")
    return k, n


def shard_scenes(names: list[str], shard: tuple[int, int]) -> list[str]:
    """Every N-th scene starting at the K-th: shards 1..N together cover each scene once."""
    k, n = shard
    return list(names)[k - 1 :: n]


# the code every row passes through besides the method's own: readers' output is
# fingerprinted per scene, this is the evaluation and the geometry it meshes and renders with
_PIPELINE_CODE = ("bench/evaluate.py", "bench/gt.py", "metrics", "geometry")
_ROOT = Path(__file__).resolve().parents[1]
_file_digests: dict[tuple, str] = {}


def _file_digest(path: Path) -> str:
    st = path.stat()
    k = (str(path), st.st_mtime_ns, st.st_size)
    if k not in _file_digests:
        _file_digests[k] = hashlib.sha1(path.read_bytes()).hexdigest()
    return _file_digests[k]


def _sources_digest(paths) -> str:
    """sha1 over the .py files at `paths` (files, or folders searched recursively)."""
    files = set()
    for p in paths:
        p = Path(p)
        if p.is_dir():
            files.update(q for q in p.rglob("*.py") if "__pycache__" not in q.parts)
        elif p.is_file():
            files.add(p)
    h = hashlib.sha1()
    for f in sorted(files):
        h.update(f.name.encode())
        h.update(_file_digest(f).encode())
    return h.hexdigest()[:16]


_imports_cache: dict[tuple, list[str]] = {}


def _imported_modules(path: Path) -> list[str]:
    """Names of the modules a source file imports, at top level or inside functions
    (absolute imports, and relative ones resolved against the file's package is left out:
    they are absolute in this project)."""
    import ast

    st = path.stat()
    k = (str(path), st.st_mtime_ns, st.st_size)
    if k not in _imports_cache:
        names = []
        try:
            tree = ast.parse(path.read_text(), str(path))
        except (SyntaxError, UnicodeDecodeError, OSError):
            tree = None
        for node in ast.walk(tree) if tree is not None else ():
            if isinstance(node, ast.Import):
                names += [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
                names.append(node.module)
                names += [f"{node.module}.{a.name}" for a in node.names]
        _imports_cache[k] = names
    return _imports_cache[k]


def _module_file(name: str) -> Path | None:
    import importlib.util

    mod = sys.modules.get(name)
    f = getattr(mod, "__file__", None) if mod is not None else None
    if f is None:
        try:
            spec = importlib.util.find_spec(name)
        except (ImportError, ValueError, AttributeError):
            return None
        f = spec.origin if spec is not None and spec.has_location else None
    return Path(f) if f and f.endswith(".py") else None


def method_code_version(method) -> str:
    """A version of a method's code: the hash of the source of every module its class and
    its bases (down to methods.base.Method) are defined in, and of every module of this
    project or of the method's own folder that those import, transitively (methods/stereo
    for planesweep-tsdf, a plug-in's helper modules); a module inside a subpackage
    (methods/volumefusion/...) stands for the whole subpackage."""
    from methods.base import Method

    roots, files = [], []
    for cls in type(method).__mro__:
        if not (isinstance(cls, type) and issubclass(cls, Method)):
            continue
        f = _module_file(cls.__module__)
        if f is None:
            continue
        mod = sys.modules.get(cls.__module__)
        pkg = getattr(mod, "__package__", "") or ""
        roots.append(f.parent if "." in pkg else f)
        files.append(f)
    if not roots:
        return "unknown"
    homes = [_ROOT] + [f.parent for f in files]
    seen, todo = set(), [f for r in roots for f in ([r] if r.is_file() else sorted(r.rglob("*.py")))]
    while todo:
        f = todo.pop()
        if f in seen:
            continue
        seen.add(f)
        for name in _imported_modules(f):
            g = _module_file(name)
            if g is not None and g not in seen and any(h in g.parents for h in homes) and "site-packages" not in g.parts:
                todo.append(g)
    return _sources_digest(sorted(seen))


def pipeline_code_version() -> str:
    return _sources_digest(_ROOT / p for p in _PIPELINE_CODE)


def scene_fingerprint(dataset, scene) -> dict:
    """What identifies the frames a row was made from: the dataset root, the scene, the
    frame selection (stride, max-frames) and the frames themselves (ids, poses, cameras).
    The GT depth content is hashed by bench.gt's own cache."""
    root = getattr(dataset, "root", None)
    poses = np.ascontiguousarray(np.round(np.asarray(scene.poses, dtype=np.float64), 6)) + 0.0  # no -0.0
    cams = np.concatenate([np.asarray(scene.K_depth, np.float64).ravel(), np.asarray(scene.K_color, np.float64).ravel(),
                           np.asarray([*scene.depth_hw, *scene.color_hw], np.float64)])
    return {
        "root": str(Path(root).resolve()) if root is not None else None,
        "scene": scene.meta.get("scene_id", scene.name),
        "stride": getattr(dataset, "stride", None),
        "max_frames": getattr(dataset, "max_frames", None),
        "frames": len(scene),
        "frame_ids_sha1": hashlib.sha1("\n".join(scene.frame_ids).encode()).hexdigest(),
        "poses_sha1": hashlib.sha1(poses.tobytes()).hexdigest(),
        "cameras_sha1": hashlib.sha1(np.round(cams, 6).tobytes()).hexdigest(),
    }


def method_key(method) -> dict:
    """The method's part of the cache key (its checkpoint is hashed once per run)."""
    return {"method": method.display_name, "config_hash": method.config_hash(), "code": method_code_version(method)}


def cache_key(method, dataset_name: str, eval_cfg: EvalConfig, scene_print: dict | None = None,
              gt_voxel_size: float = 0.04, mkey: dict | None = None) -> dict:
    """Everything that changes a row; a stored row with another key is recomputed."""
    key = {**(mkey or method_key(method)), "dataset": dataset_name, "scene": scene_print, "eval": asdict(eval_cfg),
           "gt_voxel_size": gt_voxel_size, "pipeline_code": pipeline_code_version()}
    return json.loads(json.dumps(key, sort_keys=True, default=str))  # as read back from metrics.json


def _first_line(e: BaseException) -> str:
    msg = str(e).strip().splitlines()
    return f"{type(e).__name__}: {msg[0] if msg else ''}".rstrip(": ")


def _failed_row(base: dict, message: str) -> dict:
    return dict(base, status="failed", error=message)


def _prepare_gt(scene, out: Path, dataset_name: str, voxel_size: float, notes: list[str]):
    """Attach the GT TSDF (and a GT mesh where the dataset has none) through bench.gt,
    cached under OUT/gt/<dataset>/. Without bench.gt the L1 column stays empty."""
    if scene.gt_tsdf is not None and scene.mesh() is not None:
        return scene
    try:
        from bench.gt import attach_gt
    except ImportError as e:
        notes.append(f"GT preparation unavailable ({e}): no L1")
        return scene
    return attach_gt(scene, out / "gt" / dataset_name, voxel_size=voxel_size)


def _preview_frames(scene, eval_cfg: EvalConfig) -> list[int]:
    idx = eval_frame_indices(scene, eval_cfg)
    if len(idx) <= PREVIEW_FRAMES:
        return idx
    picks = [round(j * (len(idx) - 1) / (PREVIEW_FRAMES - 1)) for j in range(PREVIEW_FRAMES)]
    return [idx[p] for p in picks]


def _reconstruction_type():
    from methods.base import Reconstruction

    return Reconstruction


def run_scene(method, scene, dataset_name: str, out: Path, eval_cfg: EvalConfig, progress: bool = False,
              notes: tuple[str, ...] = (), key: dict | None = None, row_extra: dict | None = None) -> dict:
    """Reconstruct and evaluate one scene with one method; write its artefacts and its
    row (metrics.json last). Never raises for a method's own failure (an exception,
    sys.exit, something that is not a Reconstruction): returns the row."""
    res = SceneResult(out, method.display_name, scene.name)
    res.clear()
    base = {"dataset": dataset_name, "scene": scene.name, "method": method.display_name, "label": method.display_name,
            "protocol": eval_cfg.protocol, "convention": eval_cfg.convention, "device": method.device,
            "frames": len(scene), **(row_extra or {}), "notes": "; ".join(notes)}
    key = key if key is not None else cache_key(method, dataset_name, eval_cfg)
    extra = {}
    try:
        with PeakMemory(method.device) as mem:
            t0 = time.perf_counter()
            recon = method.reconstruct(scene, progress=progress)
            seconds = time.perf_counter() - t0
    except (Exception, SystemExit) as e:  # noqa: BLE001 - a method's failure is recorded, the run goes on
        msg = f"method called sys.exit({e.code!r})" if isinstance(e, SystemExit) else _first_line(e)
        row = _failed_row(base, msg)
        res.save_row(row, key, {"traceback": traceback.format_exc()})
        return row
    base.update(seconds=seconds, peak_mb=mem.peak_mb, gpu_peak_mb=mem.gpu_peak_mb)
    if not isinstance(recon, _reconstruction_type()):
        row = _failed_row(base, f"method returned {type(recon).__name__}, not a Reconstruction")
        res.save_row(row, key)
        return row
    if recon.label:
        base["label"] = str(recon.label)
    try:
        ev = evaluate(recon, scene, eval_cfg, device=method.device, progress=progress, save_depth=res.save_depth)
        res.save_reconstruction(recon)
        res.save_frames(ev.frames)
    except Exception as e:  # noqa: BLE001 - e.g. a malformed Reconstruction
        row = _failed_row(base, f"evaluation failed: {_first_line(e)}")
        res.save_row(row, key, {"traceback": traceback.format_exc()})
        return row
    row = dict(base, **ev.metrics, status="ok", error="", notes="; ".join([*ev.notes, *notes]))
    if ev.failure:
        row.update(status="failed", error=ev.failure)
    extra["info"] = recon.info
    res.save_row(row, key, extra)
    return row


def _save_preview(out: Path, dataset_name: str, name: str, scene, eval_cfg: EvalConfig, fingerprint: dict,
                  notes: list[str]) -> None:
    """The reports' pictures of the first scene; an unreadable frame costs the pictures
    (a note in the rows), not the run."""
    try:
        frames = [scene.frame(i) for i in _preview_frames(scene, eval_cfg)]
        save_preview(out, dataset_name, name, frames, scene.mesh(), fingerprint=fingerprint)
    except Exception as e:  # noqa: BLE001 - e.g. a corrupt frame; methods reading it fail on their own
        notes.append(f"no preview pictures ({_first_line(e)})")
        print(f"warning: {dataset_name}/{name}: no preview pictures ({_first_line(e)})", file=sys.stderr)


def run_benchmark(dataset, methods: list, out: str | os.PathLike, eval_cfg: EvalConfig = EvalConfig(),
                  shard: tuple[int, int] = (1, 1), gt_voxel_size: float = 0.04, progress: bool = True) -> RunSummary:
    """Run every method on the shard's scenes of `dataset` (anything with `.name`,
    `.scene_names` and `.load_scene(name) -> Scene`; `.root`, `.stride`, `.max_frames`
    where it has them). Rows of every scene, run or cached, come back in the summary;
    each row says the split's size and the shard it was made in."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    names = list(dataset.scene_names)
    row_extra = {"split_scenes": len(names), "shard": f"{shard[0]}/{shard[1]}"}
    mkeys = {id(m): method_key(m) for m in methods}
    summary = RunSummary()
    bar = tqdm(shard_scenes(names, shard), desc="scenes", unit="scene", disable=not progress)
    for scene_id in bar:
        bar.set_postfix_str(scene_id)
        name = safe_scene_name(scene_id)
        notes: list[str] = []
        try:
            scene = dataset.load_scene(scene_id)
            fingerprint = scene_fingerprint(dataset, scene)
        except Exception as e:  # noqa: BLE001 - one unreadable scene fails its rows only
            _fail_all(summary, methods, dataset.name, name, out, eval_cfg, row_extra,
                      f"loading the scene failed: {_first_line(e)}", None, gt_voxel_size, mkeys)
            continue
        keys = {id(m): cache_key(m, dataset.name, eval_cfg, fingerprint, gt_voxel_size, mkeys[id(m)]) for m in methods}
        todo = []
        for m in methods:
            res = SceneResult(out, m.display_name, name)
            if res.is_done(keys[id(m)]):
                summary.rows.append(read_json(res.metrics_path)["row"])
                summary.skipped += 1
            else:
                todo.append(m)
        need_preview = not preview_is_current(out, dataset.name, name, fingerprint)
        if not todo and not need_preview:
            continue
        try:
            scene = _prepare_gt(scene, out, dataset.name, gt_voxel_size, notes)
            scene.mesh()  # a corrupt GT mesh fails the scene here, once
        except Exception as e:  # noqa: BLE001 - GT that cannot be read or prepared fails this scene's rows only
            _fail_all(summary, todo, dataset.name, name, out, eval_cfg, row_extra,
                      f"reading its GT failed: {_first_line(e)}", fingerprint, gt_voxel_size, mkeys, len(scene))
            continue
        if need_preview:
            _save_preview(out, dataset.name, name, scene, eval_cfg, fingerprint, notes)
        for m in todo:
            row = run_scene(m, scene, dataset.name, out, eval_cfg, progress=progress, notes=tuple(notes),
                            key=keys[id(m)], row_extra=row_extra)
            summary.rows.append(row)
            summary.ran += 1
            summary.failed += row["status"] != "ok"
    return summary


def _fail_all(summary: RunSummary, methods, dataset_name: str, name: str, out: Path, eval_cfg: EvalConfig,
              row_extra: dict, message: str, fingerprint, gt_voxel_size: float, mkeys: dict, frames=None) -> None:
    for m in methods:
        row = _failed_row({"dataset": dataset_name, "scene": name, "method": m.display_name, "label": m.display_name,
                           "protocol": eval_cfg.protocol, "convention": eval_cfg.convention, "frames": frames,
                           **row_extra}, message)
        res = SceneResult(out, m.display_name, name)
        res.clear()
        res.save_row(row, cache_key(m, dataset_name, eval_cfg, fingerprint, gt_voxel_size, mkeys[id(m)]),
                     {"traceback": traceback.format_exc()})
        summary.rows.append(row)
        summary.failed += 1
