"""End to end: VolumeFusionNet (stage 1 + stage 2, 1.0 L_Z + 0.5 L_M + 2.0 L_TSDF) overfits
one crop of one tiny synthetic room, and its TSDF meshes into that room's surfaces.

The cpu config with sizes shrunk for a test that trains a few hundred steps on two cores:
48 x 64 images, 16 depth planes, one hourglass stack per stage, a 24^3 crop (1.9 m) at the
cpu config's 8 cm, 3 reference views; lr 3e-3 (one sample, no need for the slow schedule).
Measured on this configuration: L1 0.127 / F 0.66 after 25 steps, L1 0.066 / F 0.91 after 50.
"""
import numpy as np
import torch
from torch.utils.data import default_collate

from methods.config import load_config
from bench.training.stage2_task import Stage2Task
from bench.training.volume_data import VolumeDataset, batch_grid, unbatch
from geometry.tsdf import tsdf_to_mesh
from geometry.types import TSDFVolume
from methods.volumefusion.config import VolumeFusionConfig
from metrics.mesh import point_metrics
from metrics.points import sample_surface
from metrics.tsdf import tsdf_l1

TINY = [
    "stage1.image_height=48", "stage1.image_width=64", "stage1.depth_planes=16", "stage1.hourglass_stacks=1",
    "stage2.hourglass_stacks=1", "stage2.train_volume=[24,24,24]", "stage2.views_per_volume=3", "train.lr=0.003",
]
STEPS = 80


def test_end_to_end_training_overfits_one_scene_to_its_tsdf_and_surfaces():
    torch.manual_seed(0)
    torch.set_num_threads(2)
    from bench.synthetic import make_scene

    cfg = load_config(VolumeFusionConfig, "volumefusion/cpu.yaml", TINY)
    scene = make_scene(seed=0, n_frames=12, hw=(cfg.stage1.image_height, cfg.stage1.image_width))
    sample = VolumeDataset([scene], cfg, samples_per_scene=1)[0]
    batch = default_collate([sample])
    task = Stage2Task()
    model = task.build_model(cfg)
    opt = torch.optim.Adam(model.parameters(), lr=cfg.train.lr)
    first = None
    for _ in range(STEPS):
        loss, parts = task.compute_loss(model, batch, cfg)
        opt.zero_grad()
        loss.backward()
        opt.step()
        first = first if first is not None else parts
    assert parts["loss_tsdf"] < first["loss_tsdf"] and parts["loss_depth"] < first["loss_depth"]

    b = unbatch(batch)
    with torch.no_grad():
        out = model(b["images"], b["K"], b["cam_to_world"], batch_grid(b))
    grid = batch_grid(b)
    gt = TSDFVolume(np.asarray(grid.origin), grid.voxel_size, b["gt_tsdf"].numpy())
    pred = TSDFVolume(np.asarray(grid.origin), grid.voxel_size, out["tsdf"].numpy())
    l1 = tsdf_l1(pred, gt)
    gt_pts = sample_surface(tsdf_to_mesh(gt), 20000, seed=0)
    pred_pts = sample_surface(tsdf_to_mesh(pred), 20000, seed=1)
    f = point_metrics(pred_pts, gt_pts, threshold=0.05)
    print(f"overfit: L1 {l1:.3f}, F {f['fscore']:.3f} (P {f['prec']:.3f} R {f['recall']:.3f}), parts {parts}")
    assert len(gt_pts) > 0
    assert l1 < 0.1
    assert f["fscore"] > 0.5
