"""A depth sensor's faults on exact rendered depth: Kinect-like or time-of-flight.

ScanNet's depth comes from a structured-light sensor (Structure.io, Kinect-class): its
axial noise grows with the square of depth, it has no depth along object edges (the
projector's shadow, mixed pixels) and it drops blobs where the pattern is not seen
(dark, shiny or grazing surfaces). `kinect_depth` applies the three to an exact depth
map, from a seeded generator, so the same seed gives the same faults.

A time-of-flight camera (Kinect v2, Azure Kinect, phone LiDAR) measures the phase of its
own modulated light: its noise grows about linearly with distance, pixels across a depth
step mix the foreground's and the background's return (flying pixels; most are filtered
out, leaving holes), and too weak a return (dark or far surfaces) gives no depth.
`tof_depth` applies them.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

DEPTH_MODELS = ("exact", "kinect", "tof")  # SyntheticConfig.depth_models draws among these, in this order


@dataclass
class ToFModel:
    """Parameters of `tof_depth`; the defaults are a Kinect v2 / Azure Kinect-class camera."""

    sigma_m: float = 0.002         # noise std at z = 0 (m) ...
    sigma_per_m: float = 0.003     # ... growing by this per metre: 8 mm at 2 m, 14 mm at 4 m (Azure Kinect: <= 17 mm)
    max_range_m: float = 4.5       # no return beyond (Kinect v2's specified range, 0.5-4.5 m)
    min_return: float = 0.01       # no return where reflectance / z^2 (z in m) is below this: dark or far surfaces
    edge_rel: float = 0.03         # depth-step test, as kinect_depth's edge_rel
    flying: float = 0.3            # fraction of the pixels at a depth step that read a mix of both sides, not 0

    def __post_init__(self):
        if min(self.sigma_m, self.sigma_per_m, self.min_return, self.edge_rel) < 0 or self.max_range_m <= 0:
            raise ValueError("tof model: sigma_m, sigma_per_m, min_return, edge_rel must be >= 0, max_range_m > 0")
        if not 0 <= self.flying <= 1:
            raise ValueError(f"tof model: flying is a fraction, got {self.flying}")

    def sigma(self, depth_m: np.ndarray) -> np.ndarray:
        """Noise std (m) at depth z (m): sigma_m + sigma_per_m z."""
        return self.sigma_m + self.sigma_per_m * np.asarray(depth_m, np.float64)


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
    discontinuity (depth_steps with edge_rel) also read 0 (edge shadows).
    blob_px: blob size in pixels (default 1/60 of the image width)."""
    from scipy.ndimage import gaussian_filter

    depth = np.asarray(depth_m, np.float32)
    valid = depth > 0
    out = depth.astype(np.float64)
    if noise > 0:
        out = out + rng.standard_normal(depth.shape) * (noise * kinect_sigma(depth))
    if holes > 0:
        h, w = depth.shape
        valid &= ~depth_steps(depth, valid, edge_rel)
        field = gaussian_filter(rng.standard_normal(depth.shape), blob_px or max(w / 60.0, 1.0), mode="wrap")
        valid &= field > np.quantile(field, min(holes, 1.0))
    return np.where(valid & (out > 0), out, 0).astype(np.float32)


def depth_steps(depth_m: np.ndarray, valid: np.ndarray, edge_rel: float) -> np.ndarray:
    """H x W bool: pixels at a depth discontinuity, where the second difference of inverse
    depth along a row or a column exceeds edge_rel of the inverse depth (0 on any plane,
    whatever its slant, so only steps count)."""
    inv = np.where(valid, 1.0 / np.maximum(depth_m, 1e-6), 0.0)
    pad = np.pad(inv, 1, mode="edge")
    rows = np.abs(pad[1:-1, 2:] - 2 * inv + pad[1:-1, :-2])
    cols = np.abs(pad[2:, 1:-1] - 2 * inv + pad[:-2, 1:-1])
    return ~(np.maximum(rows, cols) <= edge_rel * inv)


def tof_depth(
    depth_m: np.ndarray, rng: np.random.Generator, reflectance: np.ndarray | None = None, model: ToFModel = ToFModel()
) -> np.ndarray:
    """depth_m (H x W float32 metres, 0 = invalid) as a time-of-flight camera reads it.

    Noise N(0, model.sigma(z)); at a depth step (depth_steps) a `flying` fraction of the
    pixels read a depth drawn uniformly between the nearest and the farthest surface of
    their 3 x 3 neighbourhood, the rest read 0; no depth beyond max_range_m, nor where
    reflectance (H x W in [0, 1]; None = 1) / z^2 < min_return."""
    from scipy.ndimage import maximum_filter, minimum_filter

    depth = np.asarray(depth_m, np.float32)
    valid = depth > 0
    z = depth.astype(np.float64)
    noise = rng.standard_normal(depth.shape)
    steps = depth_steps(depth, valid, model.edge_rel) & valid
    fly = steps & (rng.random(depth.shape) < model.flying)
    near = minimum_filter(np.where(valid, z, np.inf), size=3, mode="nearest")
    far = maximum_filter(z, size=3, mode="nearest")
    z = np.where(fly, near + rng.random(depth.shape) * (far - near), z)
    out = z + noise * model.sigma(z)
    valid &= (~steps | fly) & (depth <= model.max_range_m)
    if reflectance is not None:
        valid &= np.asarray(reflectance, np.float64) >= model.min_return * z**2
    return np.where(valid & (out > 0), out, 0).astype(np.float32)
