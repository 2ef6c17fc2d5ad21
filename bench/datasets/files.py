"""Reading the small files of dataset layouts, with errors that name the file.

Every function takes `who` (the reader's name, e.g. "ScanNetReader") and a `rel` path
shown in messages, and raises `DatasetError` (a ValueError) for bad input: never a raw
traceback from inside numpy or PIL.
"""
from __future__ import annotations

import io
from pathlib import Path

import numpy as np
from PIL import Image, UnidentifiedImageError

# 16-bit greyscale modes PIL opens a uint16 PNG as (older Pillow used "I")
_UINT16_MODES = ("I;16", "I;16L", "I;16B", "I;16N", "I")


class DatasetError(ValueError):
    """Bad or missing dataset input; the message names the file and the problem."""


def read_matrix(path: Path, who: str, rel: str, shapes: tuple[tuple[int, int], ...] = ((4, 4),)) -> np.ndarray:
    """A whitespace-separated text matrix (float64) of one of `shapes`.

    Non-finite entries (ScanNet writes `-inf` for lost tracking) are kept: the caller
    decides what a non-finite pose means.
    """
    try:
        text = Path(path).read_text()
    except FileNotFoundError:
        raise DatasetError(f"{who}: {rel} is missing") from None
    except (OSError, UnicodeDecodeError) as e:
        raise DatasetError(f"{who}: cannot read {rel} ({e})") from None
    rows = [line.split() for line in text.splitlines() if line.strip()]
    if not rows:
        raise DatasetError(f"{who}: {rel} is empty, expected a {_shape_words(shapes)} matrix")
    ncols = {len(r) for r in rows}
    if len(ncols) != 1:
        raise DatasetError(f"{who}: {rel} has rows of different lengths {sorted(ncols)}, expected {_shape_words(shapes)}")
    shape = (len(rows), ncols.pop())
    if shape not in shapes:
        raise DatasetError(
            f"{who}: {rel} has {shape[0]} rows of {shape[1]} numbers, expected {_shape_words(shapes)}"
        )
    try:
        return np.array([[float(x) for x in r] for r in rows], dtype=np.float64)
    except ValueError as e:
        raise DatasetError(f"{who}: {rel} holds a value that is not a number ({e})") from None


def _shape_words(shapes) -> str:
    return " or ".join(f"{r}x{c}" for r, c in shapes)


def intrinsics_3x3(M: np.ndarray, who: str, rel: str) -> np.ndarray:
    """The 3x3 pinhole K of a 3x3 or 4x4 intrinsic matrix, checked for sanity."""
    K = np.array(M[:3, :3], dtype=np.float64)
    if not np.isfinite(K).all() or K[0, 0] <= 0 or K[1, 1] <= 0 or K[2, 2] != 1:
        raise DatasetError(f"{who}: {rel} is not a pinhole intrinsic matrix (fx, fy > 0, K[2,2] = 1): {K.tolist()}")
    return K


def check_intrinsics_fit(K: np.ndarray, hw: tuple[int, int], who: str, rel: str) -> np.ndarray:
    """K (3x3) of images of size hw = (H, W): its principal point must lie in the image.
    A K that does not belong to its images (cx = -5000) is refused here, not left to
    make a fusion library allocate a volume the size of the frustum it implies."""
    h, w = hw
    cx, cy = float(K[0, 2]), float(K[1, 2])
    if not (-0.5 <= cx <= w - 0.5 and -0.5 <= cy <= h - 0.5):  # pixel centres at integers
        raise DatasetError(
            f"{who}: {rel} puts the principal point at (cx, cy) = ({cx:g}, {cy:g}), outside the "
            f"{h}x{w} (HxW) images it belongs to"
        )
    return K


def check_image_size(hw: tuple[int, int], who: str, rel: str, what: str) -> tuple[int, int]:
    """(H, W) a header or metadata file announces: both positive."""
    h, w = (int(x) for x in hw)
    if h <= 0 or w <= 0:
        raise DatasetError(f"{who}: {rel} gives {what} images of {h}x{w} (HxW); both must be positive")
    return h, w


# A pose whose rotation is off orthonormal by at most this (max |R R^T - I| entry) is
# taken as rounded and replaced by its nearest rotation: ScanNet prints poses with 6
# decimals (%f, about 2e-6 off), the real 7-Scenes poses are about 1e-4 off. Beyond it the
# 3x3 is scaled or sheared: not a camera pose.
POSE_ORTHONORMAL_TOL = 1e-2
POSE_BOTTOM_ROW_TOL = 1e-6  # |bottom row - (0, 0, 0, 1)|


def rigid_poses(poses: np.ndarray, rels, who: str) -> np.ndarray:
    """N x 4 x 4 cam_to_world as proper rigid transforms (a copy, float64).

    rels: N names shown in messages (`scene/pose/17.txt`). Each finite pose's rotation is
    replaced by its nearest rotation (SVD, R = U V^T) and its bottom row set to
    (0, 0, 0, 1) exactly; a pose that is not rigid (all zero, scaled, sheared, a
    reflection, a bottom row other than 0 0 0 1) raises a DatasetError naming its file.
    Non-finite poses (lost tracking) are kept as they are: the caller drops them.
    """
    out = np.array(poses, dtype=np.float64).reshape(-1, 4, 4)
    finite = np.flatnonzero(np.isfinite(out).all(axis=(1, 2)))
    if len(finite) == 0:
        return out
    P = out[finite]
    R = P[:, :3, :3]
    dev = np.abs(R @ R.transpose(0, 2, 1) - np.eye(3)).max(axis=(1, 2))
    det = np.linalg.det(R)
    bottom = np.abs(P[:, 3] - np.array([0.0, 0.0, 0.0, 1.0])).max(axis=1)
    bad = np.flatnonzero((dev > POSE_ORTHONORMAL_TOL) | (det <= 0) | (bottom > POSE_BOTTOM_ROW_TOL))
    if len(bad):
        k = bad[0]
        if not np.any(R[k]):
            why = "its rotation is all zero"
        elif bottom[k] > POSE_BOTTOM_ROW_TOL:
            why = f"its bottom row is {' '.join(f'{v:g}' for v in P[k, 3])}, expected 0 0 0 1"
        elif dev[k] > POSE_ORTHONORMAL_TOL:
            why = (f"its rotation is scaled or sheared (R R^T differs from I by {dev[k]:.3g}, "
                   f"more than the {POSE_ORTHONORMAL_TOL:g} that rounding explains)")
        else:
            why = f"its rotation is a reflection (det R = {det[k]:.3g})"
        more = f" ({len(bad) - 1} more poses like it)" if len(bad) > 1 else ""
        raise DatasetError(f"{who}: {rels[finite[k]]} is not a rigid camera pose: {why}{more}")
    U, _, Vt = np.linalg.svd(R)
    P[:, :3, :3] = U @ Vt  # det > 0 and nearly orthonormal: U V^T is the nearest rotation
    P[:, 3] = (0.0, 0.0, 0.0, 1.0)
    out[finite] = P
    return out


def _open_image(path: Path, who: str, rel: str, data: bytes | None = None) -> Image.Image:
    try:
        img = Image.open(io.BytesIO(data) if data is not None else path)
        img.load()
        return img
    except FileNotFoundError:
        raise DatasetError(f"{who}: {rel} is missing") from None
    except (UnidentifiedImageError, OSError, SyntaxError, ValueError) as e:
        raise DatasetError(f"{who}: {rel} is not a readable image ({e})") from None


def image_hw(path: Path, who: str, rel: str) -> tuple[int, int]:
    """(H, W) of an image, from its header only."""
    try:
        with Image.open(path) as img:
            w, h = img.size
    except FileNotFoundError:
        raise DatasetError(f"{who}: {rel} is missing") from None
    except (UnidentifiedImageError, OSError, SyntaxError, ValueError) as e:
        raise DatasetError(f"{who}: {rel} is not a readable image ({e})") from None
    return int(h), int(w)


def read_color(path: Path | None, who: str, rel: str, data: bytes | None = None) -> np.ndarray:
    """H x W x 3 uint8 RGB from an image file (or its encoded bytes)."""
    img = _open_image(path, who, rel, data)
    if img.mode not in ("RGB", "RGBA", "L", "P", "CMYK", "YCbCr"):
        raise DatasetError(f"{who}: {rel} has image mode {img.mode}, expected 8-bit RGB colour")
    if img.mode != "RGB":
        img = img.convert("RGB")
    return np.asarray(img, dtype=np.uint8)


def depth_from_uint16(raw: np.ndarray, depth_shift: float = 1000.0, invalid: int | None = None) -> np.ndarray:
    """uint16 depth units to float32 metres, 0 = invalid (and `invalid` -> 0)."""
    depth = raw.astype(np.float32) / np.float32(depth_shift)
    if invalid is not None:
        depth[raw == invalid] = 0.0
    return depth


def read_raw_depth_png(path: Path, who: str, rel: str, depth_shift: float = 1000.0, invalid: int | None = None) -> np.ndarray:
    """h x w float32 metres from a dataset's uint16 PNG in units of 1/depth_shift m (mm for 1000);
    store.files.read_depth_png reads the result store's (always mm, no dataset context).

    `invalid`: a raw value that means no measurement (7-Scenes: 65535); 0 always does.
    """
    img = _open_image(path, who, rel)
    unit = "millimetres" if depth_shift == 1000.0 else f"units of 1/{depth_shift:g} m"
    if img.mode not in _UINT16_MODES:
        raise DatasetError(
            f"{who}: {rel} has image mode {img.mode} ({_mode_words(img.mode)}), expected a 16-bit "
            f"greyscale PNG of depth in {unit}"
        )
    raw = np.asarray(img)
    if raw.dtype != np.uint16:
        if raw.min(initial=0) < 0 or raw.max(initial=0) > 65535:
            raise DatasetError(f"{who}: {rel} holds values outside uint16, expected depth in {unit}")
        raw = raw.astype(np.uint16)
    return depth_from_uint16(raw, depth_shift, invalid)


def _mode_words(mode: str) -> str:
    return {
        "L": "8-bit greyscale",
        "RGB": "8-bit colour",
        "RGBA": "8-bit colour with alpha",
        "F": "32-bit float",
        "1": "1-bit",
        "P": "palette",
    }.get(mode, "not 16-bit greyscale")
