"""The run loop: scenes x methods -> reconstruct (timed, memory sampled) -> evaluate ->
artefacts and one row per scene under OUT/<method>/<scene>/.

A scene whose metrics.json holds an ok row made with the same cache key is skipped, so a
rerun resumes after a crash. The key covers everything that changes a row
(bench.cache_key: the method's config and code, the frames, the evaluation settings).
A method raising on a scene (or calling sys.exit), returning something that is not a
Reconstruction or garbage (NaN vertices, ...), and a scene or GT mesh that cannot be read,
each become that scene's failed row with its message, scored as an empty reconstruction
so that it counts in means; the run goes on. An empty reconstruction (no output, an empty
mesh, no mesh) is an ok row scored as empty, with `empty` saying why.
"""
from __future__ import annotations

import os
import sys
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path

from tqdm.auto import tqdm

from bench.cache_key import cache_key, method_key, scene_fingerprint
from bench.evaluate import EvalConfig, empty_metrics, eval_frame_indices, evaluate
from bench.memory import PeakMemory  # noqa: F401 - re-exported (bench.perf)
from bench.datasets.base import describe_frames, safe_scene_name
from bench.scheduler import AUTO, shard_from_environment
from store.layout import gt_cache_dir
from store.results import SceneResult, preview_is_current, save_preview
from store.row import OK, SceneRow

PREVIEW_FRAMES = 3  # frames of each scene kept for the reports' pictures


@dataclass
class RunSummary:
    rows: list[dict] = field(default_factory=list)
    ran: int = 0
    skipped: int = 0
    failed: int = 0


def parse_shard(text: str | None) -> tuple[int, int]:
    """'K/N' (1-based) -> (K, N); None -> (1, 1); 'auto' -> this job-array task's shard
    (bench.scheduler: Slurm, Grid Engine)."""
    if not text:
        return 1, 1
    if text.strip().lower() == AUTO:
        return shard_from_environment()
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


def _first_line(e: BaseException) -> str:
    msg = str(e).strip().splitlines()
    return f"{type(e).__name__}: {msg[0] if msg else ''}".rstrip(": ")


def make_row(dataset_name: str, scene_name: str, method_name: str, eval_cfg: EvalConfig,
             row_extra: dict | None = None, **fields) -> SceneRow:
    """A scene's row before its method runs (store.row.SceneRow): identity, the run's
    settings (`row_extra`: split size, shard, frame selection) and `fields`; the runner
    fills in resources, label and columns, or fails it."""
    return SceneRow(dataset=dataset_name, scene=scene_name, method=method_name, protocol=eval_cfg.protocol,
                    convention=eval_cfg.convention, **(row_extra or {}), **fields)


def _empty_columns(eval_cfg: EvalConfig, scene=None, device: str = "cpu") -> dict:
    """The columns of an empty reconstruction: made from `scene`'s GT where it can be read
    (bench.evaluate.empty_metrics: 2D coverage 0, L1 of an unobserved volume, the
    protocol's empty 3D scores), else the protocol's empty 3D scores alone."""
    if scene is not None:
        try:
            return empty_metrics(scene, eval_cfg, device=device)
        except Exception:  # noqa: BLE001 - e.g. a frame that cannot be read: what the protocol alone says
            pass
    from metrics.mesh import empty_scores

    return dict(empty_scores(eval_cfg.protocol, curve=eval_cfg.thresholds), depth_from="none")


def _prepare_gt(scene, out: Path, dataset_name: str, voxel_size: float, notes: list[str], device: str = "cpu"):
    """Attach the GT TSDF (and a GT mesh where the dataset has none) through bench.gt,
    fused on `device` and cached under OUT/gt/<dataset>/. Without bench.gt the L1 column
    stays empty."""
    if scene.gt_tsdf is not None and scene.mesh() is not None:
        return scene
    try:
        from bench.gt import attach_gt
    except ImportError as e:
        notes.append(f"GT preparation unavailable ({e}): no L1")
        return scene
    return attach_gt(scene, gt_cache_dir(out, dataset_name), voxel_size=voxel_size, device=device)


def _preview_frames(scene, eval_cfg: EvalConfig) -> list[int]:
    idx = eval_frame_indices(scene, eval_cfg)
    if len(idx) <= PREVIEW_FRAMES:
        return idx
    picks = [round(j * (len(idx) - 1) / (PREVIEW_FRAMES - 1)) for j in range(PREVIEW_FRAMES)]
    return [idx[p] for p in picks]


def _reconstruction_type():
    from methods.base import Reconstruction

    return Reconstruction


# what a reader says of the capture itself, kept in every row's info: colour and depth stamped
# apart and how the reader posed them (TUM), and the verdict on the world's up direction
CAPTURE_INFO = ("color_depth_offset_ms", "depth_posing", "world_up_from", "up_check", "up_check_deg")


def run_scene(method, scene, dataset_name: str, out: Path, eval_cfg: EvalConfig, progress: bool = False,
              notes: tuple[str, ...] = (), key: dict | None = None, row_extra: dict | None = None,
              device: str | None = None) -> dict:
    """Reconstruct and evaluate one scene with one method; write its artefacts and its
    row (metrics.json last). The evaluation's re-fusions run on `device` (None: the
    method's). Never raises for a method's own failure (an exception, sys.exit,
    something that is not a Reconstruction): returns the row (flat, as stored)."""
    res = SceneResult(out, method.display_name, scene.name)
    res.clear()
    capture = {k: scene.meta[k] for k in CAPTURE_INFO if k in scene.meta}
    if "up_check" in capture:  # the reader's up overruled or forced: said in the row too
        notes = (*notes, capture["up_check"])
    row = make_row(dataset_name, scene.name, method.display_name, eval_cfg, row_extra,
                   device=method.device, frames=len(scene), notes="; ".join(notes))
    key = key if key is not None else cache_key(method, dataset_name, eval_cfg)
    device = device or method.device

    def failed(message: str, extra: dict | None = None) -> dict:
        return res.save_row(row.fail(message, _empty_columns(eval_cfg, scene, device)), key, extra)

    try:
        with PeakMemory(method.device) as mem:
            t0 = time.perf_counter()
            recon = method.reconstruct(scene, progress=progress)
            seconds = time.perf_counter() - t0
    except (Exception, SystemExit) as e:  # noqa: BLE001 - a method's failure is recorded, the run goes on
        msg = f"method called sys.exit({e.code!r})" if isinstance(e, SystemExit) else _first_line(e)
        return failed(msg, {"traceback": traceback.format_exc()})
    row.seconds, row.peak_mb, row.gpu_peak_mb = seconds, mem.peak_mb, mem.gpu_peak_mb
    if not isinstance(recon, _reconstruction_type()):
        return failed(f"method returned {type(recon).__name__}, not a Reconstruction")
    from methods.base import REUSED_SECONDS

    row.seconds += float((recon.info or {}).get(REUSED_SECONDS, 0.0))  # its own cost, whoever computed it first
    if recon.label:
        row.label = str(recon.label)
    try:
        ev = evaluate(recon, scene, eval_cfg, device=device, progress=progress, save_depth=res.save_depth)
        res.save_reconstruction(recon)
        res.save_frames(ev.frames)
    except Exception as e:  # noqa: BLE001 - e.g. a malformed Reconstruction
        return failed(f"evaluation failed: {_first_line(e)}", {"traceback": traceback.format_exc()})
    if getattr(method, "external", False):  # outside results (bench.external): nothing ran here
        _mark_external(row, method, recon, ev)
    row.columns, row.empty, row.notes = ev.metrics, ev.empty or "", "; ".join([*ev.notes, *notes])
    if ev.failure:  # garbage (NaN vertices, ...): failed, counted as empty
        return failed(ev.failure, {"info": {**capture, **recon.info}})
    return res.save_row(row, key, {"info": {**capture, **recon.info}})


def _mark_external(row: SceneRow, method, recon, ev) -> None:
    """An external row: marked so, no resources (nothing ran here), `empty` naming the
    missing files, notes on its files and on how a point cloud was scored."""
    from bench.external import align_columns, external_notes
    from geometry.mesh import is_point_cloud

    missing = (recon.info or {}).get("missing")
    if missing:
        ev.empty = f"missing: {missing}"
    ev.notes += external_notes(recon)
    ev.metrics.update(align_columns(recon))
    if is_point_cloud(recon.mesh):
        ev.notes.append("point cloud: culled protocol scores its points, atlas protocol splats them into the "
                        "cameras and re-fuses that depth, 2D columns score the splatted depth")
    row.label, row.external = f"{method.display_name} (external)", True
    row.seconds = row.peak_mb = row.gpu_peak_mb = float("nan")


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
                  shard: tuple[int, int] = (1, 1), gt_voxel_size: float = 0.04, progress: bool = True,
                  device: str = "cpu") -> RunSummary:
    """Run every method on the shard's scenes of `dataset` (anything with `.name`,
    `.scene_names` and `.load_scene(name) -> Scene`; `.root`, `.stride`, `.max_frames`
    where it has them). Rows of every scene, run or cached, come back in the summary;
    each row says the split's size and the shard it was made in. `device` (cpu, cuda,
    cuda:N) is where the GT preparation and the evaluation's re-fusions run."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    names = list(dataset.scene_names)
    row_extra = {"split_scenes": len(names), "shard": f"{shard[0]}/{shard[1]}",
                 "key_frames": describe_frames(getattr(dataset, "stride", 1), getattr(dataset, "key_frames", None))}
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
            cached = SceneResult(out, m.display_name, name).cached_row(keys[id(m)])
            if cached is not None:
                summary.rows.append(cached)
                summary.skipped += 1
            else:
                todo.append(m)
        need_preview = not preview_is_current(out, dataset.name, name, fingerprint)
        if not todo and not need_preview:
            _update_shared_depth(out, dataset.name, scene, eval_cfg)
            continue
        try:
            scene = _prepare_gt(scene, out, dataset.name, gt_voxel_size, notes, device)
            scene.mesh()  # a corrupt GT mesh fails the scene here, once
        except Exception as e:  # noqa: BLE001 - GT that cannot be read or prepared fails this scene's rows only
            _fail_all(summary, todo, dataset.name, name, out, eval_cfg, row_extra,
                      f"reading its GT failed: {_first_line(e)}", fingerprint, gt_voxel_size, mkeys, len(scene))
            continue
        if need_preview:
            _save_preview(out, dataset.name, name, scene, eval_cfg, fingerprint, notes)
        for m in todo:
            row = run_scene(m, scene, dataset.name, out, eval_cfg, progress=progress, notes=tuple(notes),
                            key=keys[id(m)], row_extra=row_extra, device=device)
            summary.rows.append(row)
            summary.ran += 1
            summary.failed += row["status"] != OK
        _update_shared_depth(out, dataset.name, scene, eval_cfg)
    return summary


def _update_shared_depth(out: Path, dataset_name: str, scene, eval_cfg: EvalConfig) -> None:
    """The scene's AbsRel on the pixels every own-depth method covers (store.shared_depth),
    once all methods have run on it; a failure costs that file (a warning), not the run."""
    from store.shared_depth import update_shared_depth

    settings = {"convention": eval_cfg.convention, "max_depth": eval_cfg.max_depth, "frame_stride": eval_cfg.frame_stride}

    def gt_frames():
        for i in eval_frame_indices(scene, eval_cfg):
            frame = scene.frame(i)
            yield frame.frame_id, frame.depth

    try:
        update_shared_depth(out, dataset_name, scene.name, settings, gt_frames)
    except Exception as e:  # noqa: BLE001 - e.g. an unreadable stored depth PNG
        print(f"warning: {dataset_name}/{scene.name}: no shared-pixel depth scores ({_first_line(e)})", file=sys.stderr)


def _fail_all(summary: RunSummary, methods, dataset_name: str, name: str, out: Path, eval_cfg: EvalConfig,
              row_extra: dict, message: str, fingerprint, gt_voxel_size: float, mkeys: dict, frames=None) -> None:
    """Every method's row of a scene that cannot be read: failed, scored as the protocol's
    empty reconstruction."""
    for m in methods:
        row = make_row(dataset_name, name, m.display_name, eval_cfg, row_extra, frames=frames)
        row.fail(message, _empty_columns(eval_cfg))
        res = SceneResult(out, m.display_name, name)
        res.clear()
        key = cache_key(m, dataset_name, eval_cfg, fingerprint, gt_voxel_size, mkeys[id(m)])
        summary.rows.append(res.save_row(row, key, {"traceback": traceback.format_exc()}))
        summary.failed += 1
