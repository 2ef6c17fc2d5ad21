"""2D depth metrics (supplement, section B) over one frame or a scene's frames.

z is the ground truth, z~ the prediction; a pixel counts where 0 < z < max_depth and
z~ > 0 (both finite). As printed in the supplement AbsRel and SqRel divide by the
prediction (`convention="supplement"`, the default); Atlas's evaluation code divides by
the ground truth (`convention="atlas"`). AbsDiff and RMSE do not depend on it.

A frame without a single valid pixel gives NaN metrics (and n_valid = 0); a scene's
figure (`scene_depth`, the one 2D scene aggregation) skips such frames in its frame mean
and weighs them by their zero pixels in its pooled one. `SceneDepth` scores a scene as its
frames stream by (the harness); `evaluate_depth_maps` scores a dict of frames at once.
"""
from __future__ import annotations

from typing import Mapping

import numpy as np

from metrics.aggregate import pooled_mean, scene_mean
from metrics.table import DELTA_BASE, OWN, depth_values, keys  # noqa: F401 - DELTA_BASE re-exported

CONVENTIONS = ("supplement", "atlas")
# the per-pixel error terms of metrics.table (completeness is a count, not a formula)
DEPTH_KEYS = tuple(k for k in keys("2d") if k != "completeness")


def _as_depth(name: str, depth) -> np.ndarray:
    arr = np.asarray(depth)
    if arr.ndim == 3 and arr.shape[-1] == 1:
        arr = arr[..., 0]
    if arr.ndim != 2:
        raise ValueError(f"depth_metrics: {name} must be an H x W depth map in metres, got shape {arr.shape}")
    if not np.issubdtype(arr.dtype, np.number):
        raise ValueError(f"depth_metrics: {name} must be numeric, got dtype {arr.dtype}")
    return arr.astype(np.float64)


def valid_mask(pred_m: np.ndarray, gt_m: np.ndarray, max_depth: float = 10.0) -> np.ndarray:
    """H x W bool: pixels with 0 < gt < max_depth and a positive, finite prediction."""
    gt_ok = np.isfinite(gt_m) & (gt_m > 0) & (gt_m < max_depth)
    return gt_ok & np.isfinite(pred_m) & (pred_m > 0)


def depth_metrics(pred_m, gt_m, convention: str = "supplement", max_depth: float = 10.0) -> dict:
    """Depth metrics of one H x W prediction against its H x W ground truth (metres).

    Returns abs_rel, abs_diff, sq_rel, rmse, log_rmse, delta1..3 (share of pixels with
    max(z/z~, z~/z) < 1.25^k), completeness (share of valid GT pixels that have a
    prediction), n_valid (pixels scored) and n_gt (valid GT pixels).
    `max_depth` (m): Atlas scores GT depth below 10 m.
    """
    if convention not in CONVENTIONS:
        raise ValueError(f"depth_metrics: convention must be one of {CONVENTIONS}, got {convention!r}")
    pred = _as_depth("pred_m", pred_m)
    gt = _as_depth("gt_m", gt_m)
    if pred.shape != gt.shape:
        raise ValueError(
            f"depth_metrics: prediction is {pred.shape[0]}x{pred.shape[1]} but ground truth is "
            f"{gt.shape[0]}x{gt.shape[1]}; resample the prediction to the GT camera first "
            "(geometry.camera.reproject_depth)"
        )
    gt_ok = np.isfinite(gt) & (gt > 0) & (gt < max_depth)
    mask = valid_mask(pred, gt, max_depth)
    n_gt = int(gt_ok.sum())
    n = int(mask.sum())
    out = {"n_valid": n, "n_gt": n_gt, "completeness": n / n_gt if n_gt else float("nan")}
    if n == 0:
        out.update({k: float("nan") for k in DEPTH_KEYS})
        return out
    z, zp = gt[mask], pred[mask]
    out.update(depth_values(z, zp, zp if convention == "supplement" else z))  # the formulas of metrics.table
    return out


def scene_depth(frame_rows: list[dict]) -> dict:
    """A scene's depth figures from its per-frame rows (depth_metrics), the one 2D scene
    aggregation: the per-frame average of each metric (frames with no valid pixel skipped,
    as Atlas does; counts summed; n_frames) and the frame-pooled value of each under
    '<key>_pooled' (every valid pixel of the scene weighted alike)."""
    out = scene_mean(frame_rows)
    out.update({f"{k}_pooled": v for k, v in pooled_mean(frame_rows).items() if k not in ("n_valid", "n_gt")})
    return out


class SceneDepth:
    """A scene's depth scored as its frames stream by, one prediction source at a time:
    `add` scores a frame (depth_metrics; a missing prediction scores as an empty one),
    `scene()` aggregates the rows (scene_depth). Only per-frame rows are kept, never a
    depth map. evaluate_depth_maps is this over a dict of frames."""

    def __init__(self, convention: str = "supplement", max_depth: float = 10.0):
        if convention not in CONVENTIONS:
            raise ValueError(f"depth_metrics: convention must be one of {CONVENTIONS}, got {convention!r}")
        self.convention, self.max_depth = convention, max_depth
        self.rows: list[dict] = []

    def add(self, frame_id: str, pred_m, gt_m) -> dict:
        """Score one frame: pred_m (H x W m at the GT camera, or None: no prediction)
        against gt_m (H x W m); returns its row (with 'frame')."""
        if pred_m is None:
            pred_m = np.zeros_like(np.asarray(gt_m), dtype=np.float32)
        try:
            row = depth_metrics(pred_m, gt_m, convention=self.convention, max_depth=self.max_depth)
        except ValueError as e:
            raise ValueError(f"frame {frame_id}: {e}") from e
        self.rows.append({"frame": frame_id, **row})
        return self.rows[-1]

    def scene(self) -> dict:
        return scene_depth(self.rows)


def evaluate_depth_maps(
    pred_by_frame: Mapping[str, np.ndarray],
    gt_by_frame: Mapping[str, np.ndarray],
    convention: str = "supplement",
    max_depth: float = 10.0,
) -> tuple[dict, list[dict]]:
    """Score a scene's depth maps: every frame of `gt_by_frame` (frame id -> H x W metres).

    A frame the prediction lacks scores as an empty prediction (completeness 0, no
    error terms): a method is not rewarded for skipping hard frames. Predictions must
    already be at the GT camera's resolution (the harness resamples them with
    geometry.camera.reproject_depth).

    Returns (scene, rows): rows holds one dict per frame (with 'frame'); scene is their
    aggregation (scene_depth: frame mean, '<key>_pooled', n_frames).
    """
    extra = sorted(set(pred_by_frame) - set(gt_by_frame))
    if extra:
        raise ValueError(f"evaluate_depth_maps: predictions for frames without ground truth: {extra[:5]}")
    scores = SceneDepth(convention, max_depth)
    for frame_id, gt in gt_by_frame.items():
        scores.add(frame_id, pred_by_frame.get(frame_id), gt)
    return scores.scene(), scores.rows


def evaluate_depth_sources(
    gt_by_frame: Mapping[str, np.ndarray],
    own: Mapping[str, np.ndarray] | None = None,
    from_mesh: Mapping[str, np.ndarray] | None = None,
    convention: str = "supplement",
    max_depth: float = 10.0,
) -> dict[str, tuple[dict, list[dict]]]:
    """A method's depth scored both ways the paper uses: `own` = its per-frame depth
    ("before fusion"), `from_mesh` = depth rendered from its mesh at each GT camera
    ("after fusion"; render with geometry.render.MeshRenderer). Returns
    {"own": (scene, rows), "mesh": (scene, rows)} for the sources given."""
    out = {}
    for name, preds in ((OWN, own), ("mesh", from_mesh)):
        if preds is not None:
            out[name] = evaluate_depth_maps(preds, gt_by_frame, convention, max_depth)
    return out
