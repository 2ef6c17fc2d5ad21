"""Lens distortion: pinhole calibrations with OpenCV's k1 k2 p1 p2 [k3] model, and
undistortion of colour and depth images through OpenCV (`cv2.initUndistortRectifyMap`
and `cv2.remap`, the maintained implementation of that model, the one TUM's and
nerfstudio's coefficients are written for).

An undistorted image keeps the camera's K: after `Undistorter.color` / `.depth` the
image is an ideal pinhole image with that K, which is what every method and metric
assumes. Depth is resampled with nearest-neighbour interpolation, never bilinear: a
bilinear sample across a depth edge averages the foreground and the background into a
depth where there is no surface (a "flying pixel"), and one beside a hole (0 = invalid)
averages a real depth with 0 into a depth too near. Undistortion moves pixels, not
depths: the z of the point seen along a ray is the same in the distorted and the
undistorted image, so the depth values are kept as they are.
"""
from __future__ import annotations

from functools import lru_cache
from pathlib import Path

import numpy as np

from bench.datasets.files import DatasetError

N_COEFFS = (4, 5)  # k1 k2 p1 p2 [k3]


def _cv2():
    try:
        import cv2
    except ImportError as e:  # pragma: no cover - a dependency of the package
        raise DatasetError(f"undistortion needs OpenCV (pip install opencv-python-headless): {e}") from None
    return cv2


def pinhole_K(fx: float, fy: float, cx: float, cy: float) -> np.ndarray:
    return np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]], dtype=np.float64)


def read_calibration(path: str | Path, who: str) -> tuple[np.ndarray, np.ndarray]:
    """(K 3x3, distortion (5,)) from a text file `fx fy cx cy [k1 k2 p1 p2 [k3]]` (the
    numbers TUM publishes, in that order; one line or several, `#` comments ignored)."""
    path = Path(path).expanduser()
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise DatasetError(f"{who}: calibration file {path} is missing") from None
    except (OSError, UnicodeDecodeError) as e:
        raise DatasetError(f"{who}: cannot read calibration file {path} ({e})") from None
    words = " ".join(line.split("#", 1)[0] for line in text.splitlines()).split()
    try:
        vals = [float(w) for w in words]
    except ValueError as e:
        raise DatasetError(f"{who}: calibration file {path} holds a value that is not a number ({e})") from None
    if len(vals) not in (4, 8, 9):
        raise DatasetError(f"{who}: calibration file {path} has {len(vals)} numbers, expected "
                           "'fx fy cx cy' (4), optionally followed by 'k1 k2 p1 p2' (8) or 'k1 k2 p1 p2 k3' (9)")
    fx, fy, cx, cy = vals[:4]
    if not (np.isfinite(vals).all() and fx > 0 and fy > 0):
        raise DatasetError(f"{who}: calibration file {path}: fx, fy must be positive and every value finite")
    return pinhole_K(fx, fy, cx, cy), distortion_vector(vals[4:])


def distortion_vector(coeffs) -> np.ndarray:
    """k1 k2 p1 p2 k3 as a (5,) float64 vector (missing trailing terms are 0)."""
    d = np.zeros(5, dtype=np.float64)
    c = np.asarray(list(coeffs), dtype=np.float64).ravel()
    d[: min(len(c), 5)] = c[:5]
    return d


class Undistorter:
    """Undistorts the images of one camera (K 3x3 at size hw = (H, W), distortion
    k1 k2 p1 p2 [k3]) into pinhole images with the same K. The remap tables are built on
    first use; the object pickles (to worker processes) without them."""

    def __init__(self, K: np.ndarray, dist, hw: tuple[int, int]):
        self.K = np.asarray(K, dtype=np.float64)
        self.dist = distortion_vector(dist)
        self.hw = (int(hw[0]), int(hw[1]))
        self._maps = None

    @property
    def identity(self) -> bool:
        return not np.any(self.dist)

    def __getstate__(self):
        return {**self.__dict__, "_maps": None}

    def _tables(self):
        if self._maps is None:
            cv2 = _cv2()
            h, w = self.hw
            self._maps = cv2.initUndistortRectifyMap(self.K, self.dist, None, self.K, (w, h), cv2.CV_32FC1)
        return self._maps

    def _remap(self, image: np.ndarray, nearest: bool) -> np.ndarray:
        if self.identity:
            return image
        if tuple(image.shape[:2]) != self.hw:
            raise ValueError(f"Undistorter: image is {image.shape[0]}x{image.shape[1]}, its calibration is for "
                             f"{self.hw[0]}x{self.hw[1]}")
        cv2 = _cv2()
        mx, my = self._tables()
        interp = cv2.INTER_NEAREST if nearest else cv2.INTER_LINEAR
        return cv2.remap(image, mx, my, interp, borderMode=cv2.BORDER_CONSTANT, borderValue=0)

    def color(self, image: np.ndarray) -> np.ndarray:
        """H x W x 3 uint8, bilinear (pixels outside the lens' view are black)."""
        return self._remap(np.ascontiguousarray(image), nearest=False)

    def depth(self, depth_m: np.ndarray) -> np.ndarray:
        """h x w float32 metres, nearest neighbour (0 = no depth where nothing maps)."""
        return self._remap(np.ascontiguousarray(depth_m, dtype=np.float32), nearest=True)


def undistorter(K: np.ndarray, dist, hw: tuple[int, int]) -> Undistorter:
    """The Undistorter of one camera, shared by the frames that have it: a capture with one
    camera builds its remap tables once; one with per-frame intrinsics keeps only the
    last few tables (each is 8 bytes a pixel)."""
    K = np.asarray(K, dtype=np.float64)
    d = distortion_vector(dist)
    return _cached(K.tobytes(), d.tobytes(), (int(hw[0]), int(hw[1])))


@lru_cache(maxsize=4)
def _cached(K_bytes: bytes, dist_bytes: bytes, hw: tuple[int, int]) -> Undistorter:
    return Undistorter(np.frombuffer(K_bytes).reshape(3, 3), np.frombuffer(dist_bytes), hw)
