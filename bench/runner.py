"""The run loop: scenes x methods -> reconstruct (timed, memory sampled) -> evaluate ->
artefacts and one row per scene under OUT/<method>/<scene>/.

A scene whose metrics.json holds an ok row made with the same cache key (the method's
`config_hash()` and the evaluation settings) is skipped, so a rerun resumes after a crash.
A method raising on a scene, or returning an empty mesh, becomes a failed row with its
message; the run goes on.
"""
from __future__ import annotations

import os
import threading
import time
import traceback
from dataclasses import asdict, dataclass, field
from pathlib import Path

from tqdm.auto import tqdm

from bench.evaluate import EvalConfig, eval_frame_indices, evaluate
from bench.datasets.base import safe_scene_name
from bench.results import SceneResult, preview_dir, read_json, save_preview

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


def cache_key(method, dataset_name: str, eval_cfg: EvalConfig) -> dict:
    return {"config_hash": method.config_hash(), "dataset": dataset_name, "eval": asdict(eval_cfg)}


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


def run_scene(method, scene, dataset_name: str, out: Path, eval_cfg: EvalConfig, progress: bool = False,
              notes: tuple[str, ...] = ()) -> dict:
    """Reconstruct and evaluate one scene with one method; write its artefacts and its
    row (metrics.json last). Never raises for a method's own failure: returns the row."""
    res = SceneResult(out, method.display_name, scene.name)
    res.clear()
    base = {"dataset": dataset_name, "scene": scene.name, "method": method.display_name, "label": method.display_name,
            "protocol": eval_cfg.protocol, "convention": eval_cfg.convention, "device": method.device,
            "frames": len(scene)}
    key = cache_key(method, dataset_name, eval_cfg)
    extra = {}
    try:
        with PeakMemory(method.device) as mem:
            t0 = time.perf_counter()
            recon = method.reconstruct(scene, progress=progress)
            seconds = time.perf_counter() - t0
    except Exception as e:  # noqa: BLE001 - a method's failure is recorded, the run goes on
        row = _failed_row(base, _first_line(e))
        res.save_row(row, key, {"traceback": traceback.format_exc()})
        return row
    base.update(seconds=seconds, peak_mb=mem.peak_mb, gpu_peak_mb=mem.gpu_peak_mb)
    if recon.label:
        base["label"] = recon.label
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


def run_benchmark(dataset, methods: list, out: str | os.PathLike, eval_cfg: EvalConfig = EvalConfig(),
                  shard: tuple[int, int] = (1, 1), gt_voxel_size: float = 0.04, progress: bool = True) -> RunSummary:
    """Run every method on the shard's scenes of `dataset` (anything with `.name`,
    `.scene_names` and `.load_scene(name) -> Scene`). Rows of every scene, run or cached,
    come back in the summary."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    names = list(dataset.scene_names)
    summary = RunSummary()
    bar = tqdm(shard_scenes(names, shard), desc="scenes", unit="scene", disable=not progress)
    for scene_id in bar:
        bar.set_postfix_str(scene_id)
        name = safe_scene_name(scene_id)
        todo = []
        for m in methods:
            res = SceneResult(out, m.display_name, name)
            if res.is_done(cache_key(m, dataset.name, eval_cfg)):
                summary.rows.append(read_json(res.metrics_path)["row"])
                summary.skipped += 1
            else:
                todo.append(m)
        need_preview = not (preview_dir(out, dataset.name, name) / "cameras.json").exists()
        if not todo and not need_preview:
            continue
        notes: list[str] = []
        try:
            scene = dataset.load_scene(scene_id)
            scene = _prepare_gt(scene, out, dataset.name, gt_voxel_size, notes)
        except Exception as e:  # noqa: BLE001 - one unreadable scene fails its rows only
            for m in todo:
                row = _failed_row({"dataset": dataset.name, "scene": name, "method": m.display_name,
                                   "label": m.display_name, "protocol": eval_cfg.protocol,
                                   "convention": eval_cfg.convention}, f"loading the scene failed: {_first_line(e)}")
                SceneResult(out, m.display_name, name).save_row(row, cache_key(m, dataset.name, eval_cfg))
                summary.rows.append(row)
                summary.failed += 1
            continue
        if need_preview:
            frames = [scene.frame(i) for i in _preview_frames(scene, eval_cfg)]
            save_preview(out, dataset.name, name, frames, scene.mesh())
        for m in todo:
            row = run_scene(m, scene, dataset.name, out, eval_cfg, progress=progress, notes=tuple(notes))
            summary.rows.append(row)
            summary.ran += 1
            summary.failed += row["status"] != "ok"
    return summary
