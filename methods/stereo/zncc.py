"""ZNCC plane-sweep stereo of one reference frame, and the checks of its depth (the
neighbours' consistency, normals), in PyTorch on any device; methods.stereo.multiview
runs it over a scene.

Per reference frame: its neighbours (chosen by baseline and view angle from the poses
alone) are warped onto the depth planes of `geometry.depth_planes` (the hypotheses of
VolumeFusion's stage 1, z_min * D / d), a windowed zero-mean normalised cross-correlation
(ZNCC, box filters) scores each plane per neighbour, the scores are aggregated over
neighbours (mean or mean of the best k), the best plane wins (winner-take-all) and a
parabola through its two neighbours refines it in inverse depth (the plane index is
linear in inverse depth). Pixels with low texture or a low score are invalidated; a
second pass keeps only depths that the neighbours' own depth maps confirm (geometric
consistency: forward-backward reprojection within a pixel and a relative depth error).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F

from geometry.camera import camera_to_pixels, pixels_to_camera
from geometry.depth_planes import plane_depths, plane_index_to_depth, warp_to_planes


@dataclass
class StereoConfig:
    height: int = 120  # depth-map resolution: the paper's stage-1 depth is 120 x 160, Sec. 4.1
    width: int = 160
    z_min: float = 0.5  # z_min (m): plane d at z_min * D / d, Sec. 3.1 (as stage 1)
    num_planes: int = 48  # D, Sec. 3.1 (as stage 1)
    window: int = 7  # ZNCC window edge (pixels, odd)
    num_neighbours: int = 4  # at most this many source views per reference
    baseline_min: float = 0.05  # m; a neighbour closer than this gives no depth signal
    baseline_max: float = 0.8  # m; farther neighbours see too little of the same surfaces
    max_view_angle_deg: float = 35.0  # angle between optical axes
    aggregate: str = "best_k"  # mean | best_k (robust to occlusion in some neighbours)
    best_k: int = 2
    min_zncc: float = 0.4  # aggregated ZNCC below this: invalid
    min_texture_std: float = 0.015  # std of the reference window (intensity in [0, 1]) below this: invalid
    geometric_check: bool = True  # second pass: multi-view (left-right) consistency
    consistency_px: float = 1.0  # forward-backward reprojection error (pixels)
    consistency_rel_depth: float = 0.02  # relative depth disagreement
    min_consistent: int = 1  # neighbours that must confirm a depth
    depth_max: float = 0.0  # drop depths beyond this (m); 0 keeps all


def to_gray(color: np.ndarray) -> torch.Tensor:
    """H x W x 3 uint8 (or H x W) to a 1 x H x W float32 tensor in [0, 1]."""
    img = np.asarray(color, dtype=np.float32) / 255.0
    if img.ndim == 3:
        img = img @ np.array([0.299, 0.587, 0.114], np.float32)
    return torch.from_numpy(np.ascontiguousarray(img))[None]


def select_neighbours(poses: np.ndarray, index: int, cfg: StereoConfig) -> list[int]:
    """Up to cfg.num_neighbours frames for reference `index` from poses (N x 4 x 4
    cam_to_world): baseline within [baseline_min, baseline_max] and optical axes within
    max_view_angle_deg, nearest in time first."""
    centres = poses[:, :3, 3]
    axes = poses[:, :3, 2]
    base = np.linalg.norm(centres - centres[index], axis=1)
    cos = np.clip(axes @ axes[index], -1.0, 1.0)
    angle = np.degrees(np.arccos(cos))
    ok = (base >= cfg.baseline_min) & (base <= cfg.baseline_max) & (angle <= cfg.max_view_angle_deg)
    ok[index] = False
    order = np.argsort(np.abs(np.arange(len(poses)) - index), kind="stable")
    return [int(j) for j in order if ok[j]][: cfg.num_neighbours]


def _pixel_major(x: torch.Tensor) -> torch.Tensor:
    """x (... x H x W) with its leading dims innermost in memory (channels last), same values.

    avg_pool2d sums a window in the same order in either layout (the same float32 sums),
    but channels last vectorises over the leading dims: 3-4x faster on N x D planes."""
    h, w = x.shape[-2:]
    return x.reshape(1, -1, h, w).contiguous(memory_format=torch.channels_last).reshape(x.shape)


def _box(x: torch.Tensor, window: int) -> torch.Tensor:
    """Mean over a window x window box of the last two dims (any leading dims; fastest on
    a `_pixel_major` x, whose layout it keeps)."""
    h, w = x.shape[-2:]
    planes = x.reshape(1, -1, h, w)
    c = planes.shape[1]
    if c > 1:
        planes = planes.contiguous(memory_format=torch.channels_last)
        # the size-1 batch's stride as avg_pool2d's fast channels-last path expects it
        planes = planes.as_strided(planes.shape, (h * w * c, 1, w * c, c))
    y = F.avg_pool2d(planes, window, stride=1, padding=window // 2, count_include_pad=False)
    return y.reshape(x.shape)


def window_zncc(ref: torch.Tensor, warped: torch.Tensor, window: int, eps: float = 1e-6) -> torch.Tensor:
    """ZNCC of the reference against each warped neighbour on each plane.

    ref: H x W; warped: N x D x H x W. Returns N x D x H x W in [-1, 1]."""
    warped = _pixel_major(warped)
    mu_r = _box(ref, window)
    var_r = (_box(ref * ref, window) - mu_r * mu_r).clamp(min=0)
    mu_s = _box(warped, window)
    # in place on the N x D planes (fresh tensors here): the same float32 operations
    var_s = _box(warped * warped, window).sub_(mu_s * mu_s).clamp_(min=0)
    cov = _box(warped * ref, window).sub_(mu_s * mu_r)
    return cov.div_(var_s.mul_(var_r).add_(eps).sqrt_()).clamp_(-1, 1)


def aggregate_scores(zncc: torch.Tensor, valid: torch.Tensor, mode: str, k: int) -> torch.Tensor:
    """One score per plane and pixel (D x H x W) from N x D x H x W neighbour scores:
    the mean over valid neighbours (`mean`) or the mean of the best k valid (`best_k`).
    Where no neighbour is valid the score is -1."""
    if mode not in ("mean", "best_k"):
        raise ValueError(f"StereoConfig.aggregate must be 'mean' or 'best_k', got {mode!r}")
    z = zncc.masked_fill(~valid, -2.0)
    if mode == "best_k" and z.shape[0] > k:
        z = torch.topk(z, k, dim=0).values
    good = z > -1.5
    n = good.sum(0)
    s = torch.where(good, z, torch.zeros_like(z)).sum(0) / n.clamp(min=1)
    return torch.where(n > 0, s, torch.full_like(s, -1.0))


def winner_take_all(score: torch.Tensor, z_min: float, num_planes: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Best plane per pixel (D x H x W scores), refined by a parabola through the scores of
    the planes either side, in plane index (= inverse depth). Returns (depth H x W metres,
    best score H x W)."""
    best, idx = score.max(dim=0)
    d = score.shape[0]
    lo = score.gather(0, (idx - 1).clamp(min=0)[None])[0]
    hi = score.gather(0, (idx + 1).clamp(max=d - 1)[None])[0]
    denom = lo - 2 * best + hi
    offset = torch.where(denom < -1e-9, 0.5 * (lo - hi) / denom.clamp(max=-1e-9), torch.zeros_like(best))
    inner = (idx > 0) & (idx < d - 1)
    offset = torch.where(inner, offset.clamp(-0.5, 0.5), torch.zeros_like(offset))
    depth = plane_index_to_depth(idx.to(score.dtype) + offset, z_min, num_planes)
    return depth, best


def sweep_reference(
    ref_gray: torch.Tensor,
    K: torch.Tensor,
    ref_to_world: np.ndarray,
    src_grays: list[torch.Tensor],
    src_to_worlds: list[np.ndarray],
    cfg: StereoConfig,
    K_srcs: list | None = None,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Depth (H x W, 0 = invalid) and best aggregated ZNCC (H x W) of one reference.

    ref_gray, src_grays: 1 x H x W in [0, 1] on the compute device; K: 3 x 3 of the
    reference, K_srcs: the neighbours' 3 x 3 (default: K for all); poses: 4 x 4
    cam_to_world (float64)."""
    device = ref_gray.device
    h, w = ref_gray.shape[-2:]
    if not src_grays:
        return torch.zeros(h, w, device=device), torch.full((h, w), -1.0, device=device)
    world_to_srcs = np.stack([np.linalg.inv(T) for T in src_to_worlds])
    ref_to_src = torch.from_numpy(world_to_srcs @ ref_to_world).to(device)
    depths = plane_depths(cfg.z_min, cfg.num_planes, device=device)
    src = torch.stack(src_grays)  # N x 1 x H x W
    K_src = torch.stack([torch.as_tensor(k) for k in K_srcs]) if K_srcs is not None else K
    # valid: the window around the sample lies inside the neighbour (up to the homography's
    # local distortion of the window)
    warped, valid = warp_to_planes(
        src, K, K_src, ref_to_src, depths, ref_hw=(h, w), return_mask=True, border=cfg.window // 2
    )
    ref = ref_gray[0]
    zncc = window_zncc(ref, warped[:, 0], cfg.window)
    score = aggregate_scores(zncc, valid, cfg.aggregate, cfg.best_k)
    depth, best = winner_take_all(score, cfg.z_min, cfg.num_planes)
    mu = _box(ref, cfg.window)
    std = (_box(ref * ref, cfg.window) - mu * mu).clamp(min=0).sqrt()
    keep = (best >= cfg.min_zncc) & (std >= cfg.min_texture_std)
    if cfg.depth_max > 0:
        keep &= depth <= cfg.depth_max
    return torch.where(keep, depth, torch.zeros_like(depth)), best


def _transform(T: torch.Tensor, x, y, z):
    """Components of T[:3, :3] (x, y, z) + T[:3, 3], elementwise (skinny matmuls are slow on CPU)."""
    return tuple(T[r, 0] * x + T[r, 1] * y + T[r, 2] * z + T[r, 3] for r in range(3))


def _host(K) -> np.ndarray:
    """A 3 x 3 K as float64 numpy: its entries act as Python floats on any device."""
    return np.asarray(K.detach().cpu() if torch.is_tensor(K) else K, dtype=np.float64)


def consistency_count(
    depth_ref: torch.Tensor,
    K: torch.Tensor,
    ref_to_world: np.ndarray,
    depth_srcs: list[torch.Tensor],
    src_to_worlds: list[np.ndarray],
    cfg: StereoConfig,
    K_srcs: list | None = None,
) -> torch.Tensor:
    """How many neighbours confirm each reference depth (H x W int).

    A reference pixel p with depth z goes to the neighbour (pixel q), takes the neighbour's
    depth at q (nearest), comes back to pixel p' with depth z': confirmed when |p - p'| <=
    consistency_px and |z - z'| / z <= consistency_rel_depth (MVSNet / COLMAP's
    forward-backward check; with one neighbour it is the left-right check). K: the
    reference's 3 x 3, K_srcs: the neighbours' (default K)."""
    device = depth_ref.device
    h, w = depth_ref.shape
    count = torch.zeros(h, w, dtype=torch.int64, device=device)
    K = _host(K)
    v, u = torch.meshgrid(
        torch.arange(h, device=device, dtype=torch.float32), torch.arange(w, device=device, dtype=torch.float32), indexing="ij"
    )
    z = depth_ref.float()
    xr, yr = pixels_to_camera(u, v, z, K)
    for n, (depth_src, src_to_world) in enumerate(zip(depth_srcs, src_to_worlds)):
        Ks = K if K_srcs is None else _host(K_srcs[n])
        hs, ws = depth_src.shape
        ref_to_src = np.linalg.inv(src_to_world) @ ref_to_world
        T = torch.from_numpy(ref_to_src).float().to(device)
        Tinv = torch.from_numpy(np.linalg.inv(ref_to_src)).float().to(device)
        xs, ys, zs = _transform(T, xr, yr, z)
        zc = zs.clamp(min=1e-6)
        qu, qv = (torch.round(q) for q in camera_to_pixels(xs, ys, zc, Ks))
        inside = (zs > 1e-6) & (qu >= 0) & (qu < ws) & (qv >= 0) & (qv < hs)
        qi = torch.where(inside, qu, torch.zeros_like(qu)).long()
        qj = torch.where(inside, qv, torch.zeros_like(qv)).long()
        d_src = depth_src.float()[qj, qi]
        # the neighbour's point at q, back in the reference camera
        xb, yb, zb = _transform(Tinv, *pixels_to_camera(qu, qv, d_src, Ks), d_src)
        ub, vb = camera_to_pixels(xb, yb, zb.clamp(min=1e-6), K)
        reproj = torch.hypot(ub - u, vb - v)
        rel = (zb - z).abs() / z.clamp(min=1e-6)
        ok = inside & (z > 0) & (d_src > 0) & (zb > 1e-6) & (reproj <= cfg.consistency_px) & (rel <= cfg.consistency_rel_depth)
        count += ok.long()
    return count


def depth_normals(depth_m: torch.Tensor, K: torch.Tensor) -> torch.Tensor:
    """Camera-frame unit normals (H x W x 3) of a depth map (H x W, 0 = invalid), from
    central differences of the back-projected points, turned towards the camera; zero
    where a neighbour is invalid."""
    h, w = depth_m.shape
    Kd = K.to(depth_m.device, torch.float64)
    v, u = torch.meshgrid(
        torch.arange(h, device=depth_m.device, dtype=torch.float64),
        torch.arange(w, device=depth_m.device, dtype=torch.float64),
        indexing="ij",
    )
    z = depth_m.to(torch.float64)
    pts = torch.stack([*pixels_to_camera(u, v, z, Kd), z], -1)
    pad = F.pad(pts.permute(2, 0, 1)[None], (1, 1, 1, 1), mode="replicate")[0].permute(1, 2, 0)
    zp = F.pad(z[None, None], (1, 1, 1, 1))[0, 0]
    dx = pad[1:-1, 2:] - pad[1:-1, :-2]
    dy = pad[2:, 1:-1] - pad[:-2, 1:-1]
    n = torch.cross(dx, dy, dim=-1)
    n = n / torch.linalg.norm(n, dim=-1, keepdim=True).clamp(min=1e-12)
    n = torch.where((n * pts).sum(-1, keepdim=True) > 0, -n, n)
    ok = (z > 0) & (zp[1:-1, 2:] > 0) & (zp[1:-1, :-2] > 0) & (zp[2:, 1:-1] > 0) & (zp[:-2, 1:-1] > 0)
    return torch.where(ok[..., None], n, torch.zeros_like(n)).to(torch.float32)
