"""The depth planes of plane-sweep stereo (uniform in inverse depth) and the homography
warp onto them, shared by every plane-sweep stereo.

VolumeFusion's stage 1 and the classical `planesweep-tsdf` use the same fronto-parallel
planes, uniform in inverse depth: plane d (d = 1..D) lies at depth z_min * D / d
(Sec. 3.1 of the paper; 24 m .. 0.5 m for z_min = 0.5 m, D = 48). Index i = d - 1 of the
returned tensors is plane d, so index 0 is the farthest plane and inverse depth grows
linearly with the index.

Warping: a reference pixel p = (u, v, 1) on the plane at depth z is the camera-frame
point z K_ref^-1 p; in the source camera it is R z K_ref^-1 p + t, which projects to
K_src (z R K_ref^-1 p + t), i.e. the plane homography K_src (R + t n^T / z) K_ref^-1 with
n = (0, 0, 1). Pixel centres follow OpenCV (column u's centre at u).
"""
from __future__ import annotations

import torch
import torch.nn.functional as F

from geometry.camera import normalize_pixel_axis


def plane_depths(z_min: float, num_planes: int, device=None, dtype=torch.float32) -> torch.Tensor:
    """Depths (D,) in metres of the planes d = 1..D: z_min * D / d (farthest first)."""
    if num_planes < 1 or z_min <= 0:
        raise ValueError(f"plane_depths needs z_min > 0 and num_planes >= 1, got {z_min}, {num_planes}")
    d = torch.arange(1, num_planes + 1, device=device, dtype=torch.float64)
    return (z_min * num_planes / d).to(dtype)


def plane_index_to_depth(index: torch.Tensor, z_min: float, num_planes: int) -> torch.Tensor:
    """Depth of a fractional plane index i (0-based, i = d - 1): z_min * D / (i + 1).

    Inverse depth is linear in i, so sub-plane refinement interpolates i."""
    return z_min * num_planes / (index + 1)


def depth_to_plane_index(depth_m: torch.Tensor, z_min: float, num_planes: int) -> torch.Tensor:
    """Inverse of `plane_index_to_depth`: the fractional 0-based plane index of a depth."""
    return z_min * num_planes / depth_m - 1


def _batch3(K: torch.Tensor, b: int) -> torch.Tensor:
    K = torch.as_tensor(K)
    if K.dim() == 2:
        K = K.unsqueeze(0)
    if K.shape[-2:] != (3, 3):
        raise ValueError(f"K must be 3 x 3 or B x 3 x 3, got {tuple(K.shape)}")
    return K.expand(b, 3, 3)


def _plane_points(
    K_ref: torch.Tensor,
    K_src: torch.Tensor,
    ref_to_src: torch.Tensor,
    depths: torch.Tensor,
    ref_hw: tuple[int, int],
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """(u, v, z), each B x D x H*W float32: the source pixel and depth of each reference
    pixel on each plane. One plane of each coordinate after another (not u, v, z
    interleaved): the same float32 operations, contiguous, 2-3x faster on the CPU."""
    ref_to_src = torch.as_tensor(ref_to_src)
    if ref_to_src.dim() == 2:
        ref_to_src = ref_to_src.unsqueeze(0)
    b = ref_to_src.shape[0]
    dtype = torch.float64  # the homography in double; per-plane points in float32 (~1e-5 px)
    device = ref_to_src.device
    K_ref = _batch3(K_ref, b).to(device, dtype)
    K_src = _batch3(K_src, b).to(device, dtype)
    T = ref_to_src.to(device, dtype)
    depths = torch.as_tensor(depths).to(device, torch.float32)
    if depths.dim() == 1:
        depths = depths.unsqueeze(0).expand(b, -1)
    h, w = ref_hw
    v, u = torch.meshgrid(
        torch.arange(h, device=device, dtype=dtype), torch.arange(w, device=device, dtype=dtype), indexing="ij"
    )
    pix = torch.stack([u, v, torch.ones_like(u)], dim=-1).reshape(-1, 3)  # HW x 3
    A = K_src @ T[:, :3, :3] @ torch.linalg.inv(K_ref)  # B x 3 x 3
    c = (K_src @ T[:, :3, 3:]).squeeze(-1).float()  # B x 3
    rays = (pix @ A.transpose(1, 2)).float()  # B x HW x 3
    plane = depths[:, :, None]  # B x D x 1
    # B x D x HW each; in place where the result is new (the same float32 operations, fewer
    # passes over memory: these arrays are what a plane sweep's time goes to)
    q = [(plane * rays[:, None, :, k].contiguous()).add_(c[:, k, None, None]) for k in range(3)]
    z = q[2]
    z_safe = z.masked_fill(~(z > 1e-9), 1.0)
    return q[0].div_(z_safe), q[1].div_(z_safe), z


def plane_sample_grid(
    K_ref: torch.Tensor,
    K_src: torch.Tensor,
    ref_to_src: torch.Tensor,
    depths: torch.Tensor,
    ref_hw: tuple[int, int],
) -> tuple[torch.Tensor, torch.Tensor]:
    """Where each reference pixel on each plane lands in the source image.

    K_ref, K_src: 3 x 3 or B x 3 x 3; ref_to_src: B x 4 x 4 (reference camera frame to
    source camera frame); depths: (D,) or B x D. Returns (uv: B x D x H x W x 2 source
    pixel coordinates, z: B x D x H x W depth of the point in the source camera)."""
    u, v, z = _plane_points(K_ref, K_src, ref_to_src, depths, ref_hw)
    b, d = z.shape[:2]
    h, w = ref_hw
    return torch.stack([u, v], dim=-1).reshape(b, d, h, w, 2), z.reshape(b, d, h, w)


def warp_to_planes(
    src_img: torch.Tensor,
    K_ref: torch.Tensor,
    K_src: torch.Tensor,
    ref_to_src: torch.Tensor,
    depths: torch.Tensor,
    ref_hw: tuple[int, int] | None = None,
    return_mask: bool = False,
    border: float = 0.0,
):
    """Warp source images onto the reference camera's depth planes.

    src_img: B x C x Hs x Ws; K_ref (at the reference resolution ref_hw, default the
    source's), K_src (at the source resolution): 3 x 3 or B x 3 x 3; ref_to_src: B x 4 x 4;
    depths: (D,) or B x D metres. Returns B x C x D x H x W, bilinear, zeros where the
    plane point falls outside the source image or behind its camera; with return_mask
    also the B x D x H x W bool mask of the samples inside the image and at least
    `border` pixels away from its edge (a correlation window's half width).
    """
    if src_img.dim() != 4:
        raise ValueError(f"src_img must be B x C x H x W, got {tuple(src_img.shape)}")
    b, c, hs, ws = src_img.shape
    h, w = ref_hw if ref_hw is not None else (hs, ws)
    u, v, z = _plane_points(K_ref, K_src, ref_to_src.to(src_img.device), depths, (h, w))
    d = z.shape[1]
    lo = border - 0.5
    inside = z > 1e-9
    for coord, n in ((u, ws), (v, hs)):
        inside &= coord >= lo
        inside &= coord <= n - 1 - lo
    # samples outside (or behind the camera) are pushed far outside: zeros padding gives 0
    # the grid never in bf16 / fp16 (pixel 64 would be off by up to 0.25 px): a low-precision
    # image is sampled in fp32 and handed back in its own dtype
    work = torch.promote_types(src_img.dtype, torch.float32)
    outside = ~inside
    grid = torch.empty((*u.shape, 2), dtype=u.dtype, device=u.device)
    far = torch.tensor(-2.0, dtype=u.dtype, device=u.device)
    for k, (p, n) in enumerate(((u, ws), (v, hs))):  # written straight into the grid: no stack
        torch.where(outside, far, normalize_pixel_axis(p, n, inplace=True), out=grid[..., k])
    grid = grid.to(work)
    inside = inside.reshape(b, d, h, w)
    out = F.grid_sample(
        src_img.to(work), grid.reshape(b, d * h, w, 2), mode="bilinear", padding_mode="zeros", align_corners=False
    ).reshape(b, c, d, h, w).to(src_img.dtype)
    if return_mask:
        return out, inside
    return out
