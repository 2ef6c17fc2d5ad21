"""The supplement's TSDF L1: mean abs(a - a~) over the voxels with a < 1, a the GT TSDF.

Volumes follow Atlas's convention (DESIGN.md): -1 in observed free space, 0 at the
surface, positive behind it up to the truncation, 1 where never observed. So a < 1
selects every observed voxel, free space included. Open3D stores the opposite sign:
`from_open3d` converts at that boundary.

The prediction is first put on the GT grid (`align_to_grid`): the voxel sizes must be
equal and the origins differ by whole voxels. GT voxels the prediction does not cover
count as predicted 1 (unobserved); predicted voxels outside the GT grid are ignored.
"""
from __future__ import annotations

import numpy as np

from geometry.types import TSDFVolume

# tolerance on "whole voxels" and "same voxel size", relative to the voxel size
GRID_TOL = 1e-4


def from_open3d(tsdf: np.ndarray, weight: np.ndarray) -> np.ndarray:
    """Open3D's TSDF (positive in front of the surface) to Atlas's convention: sign
    flipped where observed (weight > 0), 1 where never observed. Shapes X x Y x Z."""
    tsdf = np.asarray(tsdf, dtype=np.float32)
    weight = np.asarray(weight)
    if tsdf.shape != weight.shape:
        raise ValueError(f"from_open3d: tsdf {tsdf.shape} and weight {weight.shape} differ")
    return np.where(weight > 0, -tsdf, np.float32(1.0)).astype(np.float32)


def align_to_grid(pred: TSDFVolume, gt: TSDFVolume) -> TSDFVolume:
    """The prediction resampled onto the GT grid by a whole-voxel shift (no interpolation).

    Same voxel size required; origins must differ by an integer number of voxels.
    Uncovered GT voxels get tsdf 1 and weight 0 (unobserved)."""
    vs = float(gt.voxel_size)
    if abs(float(pred.voxel_size) - vs) > GRID_TOL * vs:
        raise ValueError(
            f"align_to_grid: voxel sizes differ (prediction {pred.voxel_size} m, GT {vs} m); "
            "the L1 compares voxel against voxel, so predict on the GT's voxel size"
        )
    shift_f = (pred.origin - gt.origin) / vs
    shift = np.rint(shift_f).astype(np.int64)
    if np.any(np.abs(shift_f - shift) > GRID_TOL):
        raise ValueError(
            f"align_to_grid: origins differ by {np.round(shift_f, 4).tolist()} voxels, not whole voxels "
            f"(prediction origin {pred.origin.tolist()}, GT origin {gt.origin.tolist()}); "
            "the two grids do not share a lattice"
        )
    tsdf = np.ones(gt.shape, dtype=np.float32)
    has_weight = pred.weight is not None
    weight = np.zeros(gt.shape, dtype=np.float32) if has_weight else None
    # GT index i holds prediction index i - shift
    dst_lo = np.maximum(shift, 0)
    dst_hi = np.minimum(shift + np.array(pred.shape), np.array(gt.shape))
    if np.all(dst_hi > dst_lo):
        dst = tuple(slice(a, b) for a, b in zip(dst_lo, dst_hi))
        src = tuple(slice(a - s, b - s) for a, b, s in zip(dst_lo, dst_hi, shift))
        tsdf[dst] = pred.tsdf[src]
        if has_weight:
            weight[dst] = pred.weight[src]
    return TSDFVolume(gt.origin.copy(), vs, tsdf, weight)


def tsdf_l1(pred, gt) -> float:
    """Mean abs(a - a~) over GT voxels with a < 1 (observed, free space included).

    pred, gt: TSDFVolume (aligned with align_to_grid first) or two X x Y x Z arrays on
    the same grid. NaN if the GT observes no voxel."""
    if isinstance(pred, TSDFVolume) and isinstance(gt, TSDFVolume):
        a_pred, a = align_to_grid(pred, gt).tsdf, gt.tsdf
    elif isinstance(pred, TSDFVolume) or isinstance(gt, TSDFVolume):
        raise ValueError("tsdf_l1: pass two TSDFVolumes or two arrays on the same grid, not one of each")
    else:
        a_pred = np.asarray(pred, dtype=np.float64)
        a = np.asarray(gt, dtype=np.float64)
        if a.ndim != 3 or a_pred.shape != a.shape:
            raise ValueError(f"tsdf_l1: arrays must be X x Y x Z on one grid, got {a_pred.shape} and {a.shape}")
    mask = a < 1
    if not np.any(mask):
        return float("nan")
    if not np.all(np.isfinite(a_pred[mask])):
        raise ValueError(f"tsdf_l1: the prediction has {int((~np.isfinite(a_pred[mask])).sum())} non-finite values in observed voxels")
    return float(np.mean(np.abs(a[mask].astype(np.float64) - a_pred[mask].astype(np.float64))))


def empty_l1(gt: TSDFVolume) -> float:
    """tsdf_l1 of an empty reconstruction on `gt`'s grid: every voxel unobserved (1), so
    each observed GT voxel scores its distance to 1."""
    return tsdf_l1(TSDFVolume(gt.origin, gt.voxel_size, np.ones(gt.shape, np.float32)), gt)
