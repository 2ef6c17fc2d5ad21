"""A depth sensor's faults on exact rendered depth: Kinect-like noise and holes.

ScanNet's depth comes from a structured-light sensor (Structure.io, Kinect-class): its
axial noise grows with the square of depth, it has no depth along object edges (the
projector's shadow, mixed pixels) and it drops blobs where the pattern is not seen
(dark, shiny or grazing surfaces). `kinect_depth` applies the three to an exact depth
map, from a seeded generator, so the same seed gives the same faults.
"""
from __future__ import annotations

import numpy as np


def kinect_sigma(depth_m: np.ndarray) -> np.ndarray:
    """Axial noise std (m) at depth z (m): 0.0012 + 0.0019 (z - 0.4)^2, the Kinect v1
    model of Nguyen, Izadi and Lovell (3DIMPVT 2012), for surfaces facing the sensor."""
    return 0.0012 + 0.0019 * (np.asarray(depth_m, np.float64) - 0.4) ** 2


def kinect_depth(
    depth_m: np.ndarray,
    rng: np.random.Generator,
    noise: float = 1.0,
    holes: float = 0.02,
    edge_rel: float = 0.03,
    blob_px: float = 0.0,
) -> np.ndarray:
    """depth_m (H x W float32 metres, 0 = invalid) with a sensor's faults.

    noise: scale of the axial noise (kinect_sigma; 0 = none). holes: fraction of the
    pixels dropped in smooth random blobs (0 = none); with holes > 0, pixels at a depth
    discontinuity also read 0 (edge shadows): where the second difference of inverse
    depth along a row or a column exceeds edge_rel of the inverse depth (it is 0 on
    any plane, whatever its slant, so only steps count).
    blob_px: blob size in pixels (default 1/60 of the image width)."""
    from scipy.ndimage import gaussian_filter

    depth = np.asarray(depth_m, np.float32)
    valid = depth > 0
    out = depth.astype(np.float64)
    if noise > 0:
        out = out + rng.standard_normal(depth.shape) * (noise * kinect_sigma(depth))
    if holes > 0:
        h, w = depth.shape
        inv = np.where(valid, 1.0 / np.maximum(depth, 1e-6), 0.0)
        pad = np.pad(inv, 1, mode="edge")
        rows = np.abs(pad[1:-1, 2:] - 2 * inv + pad[1:-1, :-2])
        cols = np.abs(pad[2:, 1:-1] - 2 * inv + pad[:-2, 1:-1])
        valid &= np.maximum(rows, cols) <= edge_rel * inv
        field = gaussian_filter(rng.standard_normal(depth.shape), blob_px or max(w / 60.0, 1.0), mode="wrap")
        valid &= field > np.quantile(field, min(holes, 1.0))
    return np.where(valid & (out > 0), out, 0).astype(np.float32)
