"""VolumeFusion and its ablation variants end to end on a ScanNet export written the way
ScanNet's SensReader writes it: poses printed with 6 decimals (`%f`), so their rotations
are orthonormal only up to ~1e-6 (the case that failed every ScanNet scene)."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from PIL import Image

VARIANTS = ["volumefusion", "volumefusion:conv3d", "volumefusion:rot-interp", "volumefusion:no-mask",
            "volumefusion:no-depth"]


def _percent_f(M: np.ndarray) -> str:
    return "".join(" ".join(f"{v:f}" for v in row) + "\n" for row in M)  # SensorData.py's format


def write_scannet_export(scene, d: Path) -> None:
    """`scene` (geometry.types.Scene) in the SensReader export layout under folder d."""
    for sub in ("color", "depth", "pose", "intrinsic"):
        (d / sub).mkdir(parents=True, exist_ok=True)
    for fid in scene.frame_ids:
        f = scene.load_frame(fid)
        Image.fromarray(f.color).save(d / "color" / f"{fid}.jpg", quality=95)
        Image.fromarray(np.rint(f.depth * 1000).astype(np.uint16)).save(d / "depth" / f"{fid}.png")
        (d / "pose" / f"{fid}.txt").write_text(_percent_f(f.cam_to_world))
    for kind, K in (("color", scene.K_color), ("depth", scene.K_depth)):
        M = np.eye(4)
        M[:3, :3] = K
        (d / "intrinsic" / f"intrinsic_{kind}.txt").write_text(_percent_f(M))
        (d / "intrinsic" / f"extrinsic_{kind}.txt").write_text(_percent_f(np.eye(4)))
    h, w = scene.color_hw
    dh, dw = scene.depth_hw
    (d / f"{d.name}.txt").write_text(f"colorHeight = {h}\ncolorWidth = {w}\ndepthHeight = {dh}\ndepthWidth = {dw}\n")
    scene.mesh().export(d / f"{d.name}_vh_clean_2.ply")


@pytest.fixture(scope="module")
def scannet_export(tmp_path_factory):
    from bench.synthetic import make_scene

    root = tmp_path_factory.mktemp("scannet")
    write_scannet_export(make_scene(seed=0, n_frames=6, hw=(72, 96)), root / "scans" / "scene0707_00")
    return root


def test_the_export_really_has_rounded_rotations(scannet_export):
    off = []
    for p in (scannet_export / "scans/scene0707_00/pose").glob("*.txt"):
        R = np.loadtxt(p)[:3, :3]
        off.append(np.abs(R @ R.T - np.eye(3)).max())
    assert 1e-8 < max(off) < 1e-5


def test_volumefusion_and_every_variant_run_on_a_scannet_export_with_percent_f_poses(scannet_export, tmp_path):
    from bench.datasets import open_dataset
    from bench.evaluate import EvalConfig
    from bench.runner import run_benchmark
    from methods.base import load_method

    dataset = open_dataset("scannet", scannet_export, split="test", scenes=["scene0707_00"])
    methods = [load_method(name) for name in VARIANTS]
    summary = run_benchmark(dataset, methods, tmp_path, EvalConfig(frame_stride=3), progress=False)
    rows = {r["method"]: r for r in summary.rows}
    assert sorted(rows) == sorted(VARIANTS)
    for name, row in rows.items():
        assert row["status"] == "ok", f"{name}: {row.get('error')}"
        assert np.isfinite(row["fscore"]) and row["depth_from"] == "mesh"
