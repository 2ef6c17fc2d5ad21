"""Aggregation of metric rows as the anchors do it (Atlas's evaluate.py).

- `scene_mean(frame_rows)`: per-frame metrics averaged over a scene's frames. A frame
  with no valid pixel has NaN metrics and is skipped; counts (`n_*`) are summed.
- `dataset_mean(scene_rows)`: a dataset's figure, the mean over scenes of each
  scene's figure (NaN skipped; an inf, e.g. the accuracy of an empty mesh, is kept and
  makes the mean inf, so a failed scene is never hidden).
- `pooled_mean(rows)`: the frame-pooled variant, every valid pixel weighted alike
  (means weighted by `n_valid`, RMS keys combined in quadrature, completeness as
  total scored pixels over total valid GT pixels). It is exact, not an approximation:
  pooling per-frame rows gives the same numbers as concatenating the pixels.
  `pooled_mean(scene_rows, suffix="_pooled")` pools a dataset's pixels from scene rows.
"""
from __future__ import annotations

import math
from numbers import Real

import numpy as np

# keys that are a root of a mean of squares: pooled in quadrature
ROOT_MEAN_KEYS = ("rmse", "log_rmse")


def _is_count(key: str) -> bool:
    return key.startswith("n_")


def _numeric(value) -> bool:
    return isinstance(value, (Real, np.floating, np.integer)) and not isinstance(value, bool)


def _mean_rows(rows: list[dict], count_name: str) -> dict:
    keys: list[str] = []
    for row in rows:
        keys.extend(k for k, v in row.items() if _numeric(v) and k not in keys)
    out: dict = {}
    for key in keys:
        values = [float(r[key]) for r in rows if key in r and _numeric(r[key])]
        if _is_count(key):
            out[key] = int(sum(values))
            continue
        kept = [v for v in values if not math.isnan(v)]
        out[key] = float(np.mean(kept)) if kept else float("nan")
    out[count_name] = len(rows)
    return out


def scene_mean(frame_rows: list[dict]) -> dict:
    """Mean over frames of every numeric key (NaN skipped), counts summed, plus n_frames."""
    return _mean_rows(list(frame_rows), "n_frames")


def dataset_mean(scene_rows: list[dict]) -> dict:
    """Mean over scenes of every numeric key (NaN skipped), counts summed, plus n_scenes."""
    return _mean_rows(list(scene_rows), "n_scenes")


def pooled_mean(rows: list[dict], suffix: str = "") -> dict:
    """Pixel-pooled metrics from rows that carry n_valid and n_gt (depth rows).

    Reads `<key><suffix>` of each row (suffix "_pooled" for scene rows from
    evaluate_depth_maps) and returns plain keys. Rows with n_valid = 0 add only to n_gt.
    """
    rows = list(rows)
    for i, row in enumerate(rows):
        if "n_valid" not in row or "n_gt" not in row:
            raise ValueError(f"pooled_mean: row {i} lacks n_valid / n_gt; pooling needs pixel counts")
    n = np.array([r["n_valid"] for r in rows], dtype=np.float64)
    n_gt = float(sum(r["n_gt"] for r in rows))
    total = float(n.sum())
    out: dict = {"n_valid": int(total), "n_gt": int(n_gt)}
    out["completeness"] = total / n_gt if n_gt else float("nan")
    keys: list[str] = []
    for row in rows:
        for k, v in row.items():
            if not k.endswith(suffix) or not _numeric(v):
                continue
            base = k[: len(k) - len(suffix)] if suffix else k
            if _is_count(base) or base == "completeness" or base.endswith("_pooled") or base in keys:
                continue
            keys.append(base)
    use = n > 0
    for key in keys:
        values = np.array([float(r.get(key + suffix, np.nan)) for r in rows])
        if total == 0:
            out[key] = float("nan")
            continue
        if np.any(np.isnan(values[use])):
            raise ValueError(f"pooled_mean: {key}{suffix} is NaN in a row with valid pixels")
        if key in ROOT_MEAN_KEYS:
            out[key] = float(np.sqrt(np.sum(n[use] * values[use] ** 2) / total))
        else:
            out[key] = float(np.sum(n[use] * values[use]) / total)
    return out
