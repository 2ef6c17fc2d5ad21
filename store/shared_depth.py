"""AbsRel on the pixels every depth method covers: the shared-depth side file of a scene.

A method's own AbsRel is averaged over the pixels it predicts: a filtered plane sweep is
scored on a third of the GT pixels, a dense network on most of them, so their AbsRel
columns are not over the same pixels. After every method has run on a scene, the runner
(bench.runner) has this module take the methods whose 2D columns score their own depth
maps (`depth_from` = own) and whose row on the scene is ok, and score each of them again
on the shared pixels: those where the GT is valid (0 < gt < max_depth) and every one of
those methods has a depth. The depths are the stored ones
(OUT/<method>/<scene>/depth/<frame>.png: the own depth resampled to the GT depth camera
by the per-method evaluation, in millimetres), so a method scored alone gets its own
AbsRel back to within the millimetre rounding.

Per method (SHARED_COLUMNS): `shared_abs_rel` (the mean over evaluated frames of each
frame's AbsRel on its shared pixels, aggregated as the per-method AbsRel column is;
frames with no shared pixel skipped), `shared_pixels` (shared pixels over the scene's
evaluated frames, the same for every method of the scene) and `shared_methods` (how
many methods share them). They go to OUT/shared/<dataset>/<scene>/shared_depth.json
(store.layout), written atomically with the digest of every metrics.json they were made
from: a method that runs again makes the file stale, the next run remakes it, and
`attach` (store.results.load_rows) drops a stale one, so no method's metrics.json is
ever rewritten.
"""
from __future__ import annotations

import hashlib
from collections.abc import Callable, Iterable
from pathlib import Path

import numpy as np

from metrics.table import OWN
from store.codec import read_json, write_json
from store.files import read_depth_png
from store.layout import METRICS_FILE, RESERVED, depth_png, shared_depth_path
from store.row import OK

SCHEMA = 1
SHARED_COLUMNS = ("shared_abs_rel", "shared_pixels", "shared_methods")


def metrics_digest(path: str | Path, data: bytes | None = None) -> str:
    """sha1 of a metrics.json's bytes (`data`, where already read): what a shared-depth file was made from."""
    return hashlib.sha1(Path(path).read_bytes() if data is None else data).hexdigest()


def takes_part(row: dict, convention: str) -> bool:
    """Whether a row is scored again on the shared pixels: ok, its own depth, this convention."""
    return row.get("status") == OK and row.get("depth_from") == OWN and row.get("convention") == convention


def participants(out: str | Path, dataset_name: str, scene_name: str, convention: str) -> dict[str, Path]:
    """method -> its result folder, for the ok rows of `scene_name` in `dataset_name` with
    `convention` whose 2D columns score the method's own depth (depth_from 'own')."""
    found = {}
    for method_dir in sorted(p for p in Path(out).iterdir() if p.is_dir() and p.name not in RESERVED):
        f = method_dir / scene_name / METRICS_FILE
        if not f.exists():
            continue
        try:
            row = read_json(f).get("row", {})
        except ValueError:
            continue
        if takes_part(row, convention) and row.get("dataset") == dataset_name and "method" in row:
            found[row["method"]] = f.parent
    return found


def shared_depth_scores(gt_by_frame: dict[str, np.ndarray], preds: dict[str, dict[str, np.ndarray]],
                        convention: str = "supplement", max_depth: float = 10.0) -> dict[str, dict]:
    """The shared-pixel scores of several methods on one scene.

    gt_by_frame: frame id -> H x W GT depth (m); preds: method -> {frame id -> H x W depth
    (m, 0 = none) at the GT camera}; a frame a method lacks has no shared pixel. Returns
    method -> {shared_abs_rel, shared_pixels, shared_methods}.
    """
    from metrics.aggregate import scene_mean
    from metrics.depth import depth_metrics

    rows: dict[str, list[dict]] = {m: [] for m in preds}
    for fid, gt in gt_by_frame.items():
        maps = {}
        for m, by_frame in preds.items():
            d = by_frame.get(fid)
            if d is None:
                d = np.zeros(gt.shape, np.float32)
            if d.shape != gt.shape:
                raise ValueError(f"shared depth: {m}'s depth of frame {fid} is {d.shape}, the GT's {gt.shape}")
            maps[m] = d
        shared = np.logical_and.reduce([np.isfinite(d) & (d > 0) for d in maps.values()])
        for m, d in maps.items():
            # depth_metrics scores the pixels with a valid GT and a prediction: the shared ones
            rows[m].append(depth_metrics(np.where(shared, d, 0.0), gt, convention, max_depth))
    out = {}
    for m, r in rows.items():
        scene = scene_mean(r)
        out[m] = dict(zip(SHARED_COLUMNS, (scene["abs_rel"], int(scene["n_valid"]), len(preds))))
    return out


def update_shared_depth(out: str | Path, dataset_name: str, scene_name: str, settings: dict,
                        gt_frames: Callable[[], Iterable[tuple[str, np.ndarray]]]) -> dict | None:
    """(Re)make OUT/shared/<dataset>/<scene>/shared_depth.json when its inputs changed;
    returns its content (None: no method with own depth on the scene, the file removed).
    `settings`: the evaluation's {convention, max_depth, frame_stride}; `gt_frames()`
    yields (frame id, H x W GT depth in metres) of the evaluated frames, read only when
    the file is remade."""
    path = shared_depth_path(out, dataset_name, scene_name)
    found = participants(out, dataset_name, scene_name, settings["convention"])
    if not found:
        path.unlink(missing_ok=True)
        return None
    inputs = {m: metrics_digest(d / METRICS_FILE) for m, d in found.items()}
    if path.exists():
        try:
            stored = read_json(path)
        except ValueError:
            stored = {}
        if stored.get("schema") == SCHEMA and stored.get("inputs") == inputs and stored.get("eval") == settings:
            return stored
    gt, preds = {}, {m: {} for m in found}
    for frame_id, depth in gt_frames():
        gt[frame_id] = depth
        for m, d in found.items():
            p = depth_png(d, frame_id)
            if p.exists():
                preds[m][frame_id] = read_depth_png(p)
    doc = {"schema": SCHEMA, "dataset": dataset_name, "scene": scene_name, "eval": settings, "inputs": inputs,
           "methods": shared_depth_scores(gt, preds, settings["convention"], settings["max_depth"])}
    write_json(path, doc)
    return doc


def attach(out: str | Path, rows: list[tuple[dict, str]]) -> None:
    """Give the rows of one results folder (row, sha1 of its metrics.json) their
    SHARED_COLUMNS from OUT/shared/<dataset>/<scene>/, where that file is current: made
    from exactly the ok own-depth rows (its convention) the folder holds for that scene,
    as they are now."""
    by_scene: dict[tuple, list[tuple[dict, str]]] = {}
    for row, digest in rows:
        by_scene.setdefault((row.get("dataset"), row["scene"]), []).append((row, digest))
    for (dataset, scene), group in by_scene.items():
        path = shared_depth_path(out, str(dataset), scene)
        if not path.exists():
            continue
        try:
            doc = read_json(path)
        except ValueError:
            continue
        convention = doc.get("eval", {}).get("convention")
        own = {r["method"]: (r, d) for r, d in group if takes_part(r, convention)}
        inputs = doc.get("inputs", {})
        if set(own) != set(inputs) or any(own[m][1] != inputs[m] for m in own):
            continue  # stale: a method ran again or joined since; the next run remakes it
        for m, (r, _) in own.items():
            r.update({k: v for k, v in doc.get("methods", {}).get(m, {}).items() if k in SHARED_COLUMNS})
