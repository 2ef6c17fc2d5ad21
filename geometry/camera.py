"""Pinhole cameras in the OpenCV convention (x right, y down, z forward).

Pixel centres: the centre of column u, row v sits at (u, v), as in OpenCV. Open3D's
`create_rays_pinhole` and `VoxelBlockGrid.integrate` place it at (u + 0.5, v + 0.5);
`open3d_intrinsics` converts at that one boundary.

Poses are `cam_to_world` (4x4 float64); `world_to_cam` is its inverse.
"""
from __future__ import annotations

import numpy as np
import torch
from PIL import Image


def scale_intrinsics(K, src_hw: tuple[int, int], dst_hw: tuple[int, int]):
    """K of an image of size src_hw rescaled to dst_hw, pixel-centre aware:
    u_dst + 0.5 = s (u_src + 0.5). K: a numpy 3 x 3 (returns float64 numpy) or a torch
    ... x 3 x 3 tensor (returns a tensor of its dtype and device)."""
    sy = dst_hw[0] / src_hw[0]
    sx = dst_hw[1] / src_hw[1]
    if isinstance(K, torch.Tensor):
        K2 = K.clone()
        K2[..., 0, 0] = K[..., 0, 0] * sx
        K2[..., 1, 1] = K[..., 1, 1] * sy
        K2[..., 0, 2] = (K[..., 0, 2] + 0.5) * sx - 0.5
        K2[..., 1, 2] = (K[..., 1, 2] + 0.5) * sy - 0.5
        return K2
    K2 = np.array(K, dtype=np.float64, copy=True)
    K2[0, 0] *= sx
    K2[1, 1] *= sy
    # pixel centres: u_dst + 0.5 = sx * (u_src + 0.5)
    K2[0, 2] = (K[0, 2] + 0.5) * sx - 0.5
    K2[1, 2] = (K[1, 2] + 0.5) * sy - 0.5
    return K2


def resize_image(image: np.ndarray, K: np.ndarray, hw: tuple[int, int], nearest: bool = False):
    """Resize an image (HxW or HxWxC) to hw=(H, W) and return (image, K rescaled).

    Depth maps must use `nearest=True` so that no depth is averaged across an edge.
    """
    h, w = image.shape[:2]
    if (h, w) == tuple(hw):
        return image, np.asarray(K, dtype=np.float64)
    if image.dtype == np.float32 and image.ndim == 2:
        pil = Image.fromarray(image, mode="F")
    else:
        pil = Image.fromarray(image)
    resample = Image.NEAREST if nearest else Image.BILINEAR
    out = np.asarray(pil.resize((hw[1], hw[0]), resample=resample))
    return out, scale_intrinsics(K, (h, w), hw)


def open3d_intrinsics(K: np.ndarray) -> np.ndarray:
    """K in Open3D's pixel-centre convention (centres at +0.5) from our OpenCV one."""
    K2 = np.array(K, dtype=np.float64, copy=True)
    K2[0, 2] += 0.5
    K2[1, 2] += 0.5
    return K2


def look_at(eye, target, up=(0.0, 0.0, 1.0)) -> np.ndarray:
    """cam_to_world (OpenCV axes: z forward, y down) of a camera at `eye` looking at
    `target`, its x axis level with respect to `up` (another up is used when looking
    along it)."""
    eye = np.asarray(eye, dtype=np.float64)
    z = np.asarray(target, dtype=np.float64) - eye
    z /= np.linalg.norm(z)
    up = np.asarray(up, dtype=np.float64)
    if abs(np.dot(z, up)) > 0.9 * np.linalg.norm(up):
        up = np.roll(up, 1)
    x = np.cross(z, up)
    x /= np.linalg.norm(x)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, np.cross(z, x), z, eye
    return T


def invert_pose(T: np.ndarray) -> np.ndarray:
    """Inverse of a rigid 4x4 transform."""
    R, t = T[:3, :3], T[:3, 3]
    out = np.eye(4, dtype=np.float64)
    out[:3, :3] = R.T
    out[:3, 3] = -R.T @ t
    return out


def pixels_to_camera(u, v, z, K):
    """Camera-frame (x, y) of pixels (u, v) at depth z under a 3 x 3 K: the pinhole's
    inverse, x = (u - cx) / fx * z. u, v, z: numpy arrays or torch tensors of one shape
    (or scalars); K: numpy or torch (a CPU 3 x 3 serves CUDA tensors too)."""
    return (u - K[0, 2]) / K[0, 0] * z, (v - K[1, 2]) / K[1, 1] * z


def camera_to_pixels(x, y, z, K):
    """Pixel coordinates (u, v) of camera-frame points (x, y, z) under a 3 x 3 K:
    u = fx x / z + cx (the caller keeps z > 0). Shapes and types as pixels_to_camera."""
    return x * K[0, 0] / z + K[0, 2], y * K[1, 1] / z + K[1, 2]


def pixel_grid(h: int, w: int) -> np.ndarray:
    """(H, W, 2) array of pixel coordinates (u, v)."""
    v, u = np.mgrid[0:h, 0:w]
    return np.stack([u, v], axis=-1).astype(np.float64)


def backproject_depth(depth_m: np.ndarray, K: np.ndarray, cam_to_world: np.ndarray | None = None) -> np.ndarray:
    """Points (N, 3) of the valid pixels (depth > 0) of an HxW depth map, in world frame
    if `cam_to_world` is given, else in the camera frame. Row-major pixel order."""
    v, u = np.nonzero(depth_m > 0)
    z = depth_m[v, u].astype(np.float64)
    x, y = pixels_to_camera(u, v, z, K)
    pts = np.stack([x, y, z], axis=-1)
    if cam_to_world is not None:
        pts = pts @ cam_to_world[:3, :3].T + cam_to_world[:3, 3]
    return pts


def project_points(points, K, world_to_cam=None, eps: float = 1e-6):
    """Pixel coordinates and camera depth of points: returns (uv ... x 2, z ...).

    numpy: points N x 3 (world points with world_to_cam 4 x 4, else camera-frame), K 3 x 3;
    a point at z <= 0 gets inf/nan uv. torch: points B x N x 3 camera-frame (world_to_cam,
    B x 4 x 4, first applied when given), K B x 3 x 3; z is clamped at eps in the division,
    so uv stays finite. Either way callers keep only z > 0."""
    if isinstance(points, torch.Tensor):
        pc = transform_points(world_to_cam, points) if world_to_cam is not None else points
        z = pc[..., 2]
        zs = z.clamp(min=eps)
        u = K[:, None, 0, 0] * pc[..., 0] / zs + K[:, None, 0, 2]
        v = K[:, None, 1, 1] * pc[..., 1] / zs + K[:, None, 1, 2]
        return torch.stack([u, v], dim=-1), z
    pc = points if world_to_cam is None else points @ world_to_cam[:3, :3].T + world_to_cam[:3, 3]
    z = pc[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        u, v = camera_to_pixels(pc[:, 0], pc[:, 1], z, K)
    return np.stack([u, v], axis=-1), z


def reproject_depth(depth_m: np.ndarray, K_src: np.ndarray, K_dst: np.ndarray, dst_hw: tuple[int, int]) -> np.ndarray:
    """Resample a depth map from one camera to another that shares its pose but not its
    intrinsics or resolution (ScanNet's colour and depth cameras), by nearest sampling."""
    h, w = dst_hw
    uv = pixel_grid(h, w).reshape(-1, 2)
    # ray direction of each destination pixel, seen in the source image
    x = (uv[:, 0] - K_dst[0, 2]) / K_dst[0, 0]
    y = (uv[:, 1] - K_dst[1, 2]) / K_dst[1, 1]
    us = np.rint(K_src[0, 0] * x + K_src[0, 2]).astype(np.int64)
    vs = np.rint(K_src[1, 1] * y + K_src[1, 2]).astype(np.int64)
    hs, ws = depth_m.shape
    inside = (us >= 0) & (us < ws) & (vs >= 0) & (vs < hs)
    out = np.zeros(h * w, dtype=np.float32)
    out[inside] = depth_m[vs[inside], us[inside]]
    return out.reshape(h, w)


# ---------------------------------------------------------------- batched torch only


def backproject_pixels(depth: torch.Tensor, K: torch.Tensor) -> torch.Tensor:
    """Camera-frame points of every pixel (backproject_depth keeps only the valid ones, numpy).

    depth: B x H x W (metres); K: B x 3 x 3. Returns B x H x W x 3.
    """
    b, h, w = depth.shape
    v, u = torch.meshgrid(
        torch.arange(h, device=depth.device, dtype=depth.dtype),
        torch.arange(w, device=depth.device, dtype=depth.dtype),
        indexing="ij",
    )
    fx, fy = K[:, 0, 0].view(b, 1, 1), K[:, 1, 1].view(b, 1, 1)
    cx, cy = K[:, 0, 2].view(b, 1, 1), K[:, 1, 2].view(b, 1, 1)
    x = (u - cx) / fx * depth
    y = (v - cy) / fy * depth
    return torch.stack([x, y, depth], dim=-1)


def transform_points(T, points):
    """Rigid transforms applied to points: numpy T 4 x 4 and points ... x 3, or torch T
    B x 4 x 4 and points B x ... x 3. Same shape out."""
    if not isinstance(points, torch.Tensor):
        return points @ T[:3, :3].T + T[:3, 3]
    b = T.shape[0]
    flat = points.reshape(b, -1, 3)
    out = flat @ T[:, :3, :3].transpose(1, 2) + T[:, None, :3, 3]
    return out.reshape(points.shape)


def normalize_pixels(uv: torch.Tensor, h: int, w: int) -> torch.Tensor:
    """Pixel coordinates to grid_sample's [-1, 1] with align_corners=False."""
    return torch.stack([normalize_pixel_axis(uv[..., 0], w), normalize_pixel_axis(uv[..., 1], h)], dim=-1)


def normalize_pixel_axis(coord: torch.Tensor, size: int, inplace: bool = False) -> torch.Tensor:
    """One pixel coordinate (u along a width, v along a height of `size`) to grid_sample's
    [-1, 1] with align_corners=False; `inplace` overwrites coord (the same operations)."""
    if inplace:
        return coord.add_(0.5).div_(size).mul_(2).sub_(1)
    return (coord + 0.5) / size * 2 - 1
