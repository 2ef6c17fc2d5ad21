"""`colmap`: COLMAP with the dataset's known poses, through pycolmap (no `colmap` binary).

Sparse: SIFT features, sequential (or, for short scenes, exhaustive) matching, a
`Reconstruction` built from the known intrinsics and poses, `triangulate_points`.
Dense: `undistort_images` (pinhole), then depth and normal maps - from COLMAP's
`patch_match_stereo` where pycolmap has CUDA, else from this package's plane sweep
(methods.stereo) written in COLMAP's .bin format - then COLMAP's own `stereo_fusion`
(geometric + photometric consistency) and `poisson_meshing`. The row label says which
stereo ran: `colmap (patchmatch)` or `colmap (planesweep)`. As Atlas's COLMAP baseline,
depth beyond 5 m is dropped before fusion. The per-image depth maps that fusion consumed
(`dense/stereo/depth_maps/*.geometric.bin`, read back) feed the 2D metrics; the Poisson
mesh feeds the 3D ones.

The package by stage: `config` (ColmapConfig), `sparse` (features, matching, known-pose
triangulation), `dense` (stereo into the workspace, fusion, Poisson), `io` (pycolmap and
COLMAP's workspace and .bin files), `isolate` (a stage in a child process) and `method`
(the Colmap method, which runs them in order). `config`, `io` and `isolate` import
nothing of the package; `sparse` and `dense` import those three; `method` imports them
all; this file imports `config` and `method`: no cycle.

Every pycolmap stage runs in a spawned child process (methods.colmap.isolate, `isolate: true`):
a segfault there is this scene's failure ("colmap: poisson_meshing died with SIGSEGV"),
not the end of the run. A fused cloud smaller than `poisson_min_points` is not meshed.
"""
from methods.colmap.config import ColmapConfig
from methods.colmap.method import Colmap

__all__ = ["Colmap", "ColmapConfig"]
