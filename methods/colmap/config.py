"""The colmap method's config: COLMAP's options as this project sets them, and which dense
stereo runs (`stereo_kind`)."""
from __future__ import annotations

from dataclasses import dataclass, field

from methods.stereo.zncc import StereoConfig


@dataclass
class ColmapConfig:
    image_height: int = 480  # images given to COLMAP: the paper's 480 x 640 input, Sec. 4.1
    image_width: int = 640  # (a scene with smaller colour frames keeps its own size)
    max_num_features: int = 2048  # SIFT features per image (COLMAP: 8192)
    matching: str = "auto"  # auto | sequential | exhaustive
    exhaustive_max_frames: int = 30  # auto: exhaustive matching up to this many frames
    sequential_overlap: int = 10  # sequential matching: each image with the next 10 (quadratic overlap on)
    tri_min_angle_deg: float = 1.5  # triangulation angle (COLMAP's default)
    min_points: int = 50  # fewer triangulated points: empty reconstruction with the reason
    stereo: str = "auto"  # auto (patchmatch with CUDA, else planesweep) | patchmatch | planesweep
    planesweep: StereoConfig = field(default_factory=StereoConfig)
    patch_match_max_image_size: int = 640
    max_depth: float = 5.0  # m; Atlas's COLMAP baseline drops depth beyond 5 m
    fusion_min_num_pixels: int = 3  # pixels that must agree on a fused point (COLMAP: 5)
    fusion_max_reproj_error: float = 2.0  # px (COLMAP's default)
    fusion_max_depth_error: float = 0.01  # relative (COLMAP's default)
    fusion_max_normal_error: float = 20.0  # degrees (COLMAP: 10, for PatchMatch's normals; ours come from depth)
    normal_window: int = 7  # plane-sweep normals: from the depth averaged over this window (the ZNCC window)
    poisson_depth: int = 10  # octree depth (COLMAP: 13; 10 is ~1 cm cells over a 10 m scene)
    poisson_trim: float = 5.0  # COLMAP's default 10 trims everything here; 0-5 works
    poisson_min_points: int = 1000  # a smaller fused cloud is refused, not meshed (pycolmap 4.2's Poisson segfaults on 7 points)
    isolate: bool = True  # pycolmap's stages in a child process: a native crash fails the scene, not the run
    workspace: str = ""  # "" = a temporary folder, removed afterwards
    keep_workspace: bool = False


def stereo_kind(cfg: ColmapConfig, has_cuda: bool) -> str:
    """Which dense stereo runs: 'patchmatch' (CUDA builds) or 'planesweep'."""
    if cfg.stereo == "auto":
        return "patchmatch" if has_cuda else "planesweep"
    if cfg.stereo == "patchmatch" and not has_cuda:
        raise RuntimeError(
            "ColmapConfig.stereo=patchmatch needs a CUDA build of pycolmap (pycolmap-cuda12); "
            "this one has pycolmap.has_cuda = False. Use stereo=auto or stereo=planesweep."
        )
    if cfg.stereo not in ("patchmatch", "planesweep"):
        raise ValueError(f"ColmapConfig.stereo must be auto, patchmatch or planesweep, got {cfg.stereo!r}")
    return cfg.stereo
