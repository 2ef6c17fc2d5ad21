"""The Atlas-style single stage: features averaged over views, 3D CNN, L_TSDF only."""
from dataclasses import asdict

import numpy as np
import pytest
import torch

from methods.config import load_config
from methods.atlas import AtlasNet
from methods.volumefusion.config import VolumeFusionConfig
from methods.volumefusion.volume import VoxelGrid

torch.set_num_threads(1)
TINY = ["stage1.image_height=48", "stage1.image_width=64", "stage2.hourglass_stacks=1", "stage2.voxel_size=0.16",
        "stage2.test_volume=[40,20,40]", "stage2.chunk_voxels=24", "stage2.chunk_overlap=4", "stage2.depth_max=3.0"]


def test_feature_volume_is_the_mean_over_the_views_that_see_each_voxel():
    cfg = load_config(VolumeFusionConfig, "volumefusion/cpu.yaml", TINY)
    net = AtlasNet(cfg).double()
    K = torch.tensor([[8.0, 0, 7.5], [0, 8.0, 5.5], [0, 0, 1]], dtype=torch.float64).expand(2, 3, 3)
    T = torch.eye(4, dtype=torch.float64).expand(2, 4, 4).clone()
    T[1, 0, 3] = 1.0  # second camera 1 m to the right: the frusta overlap in part
    feats = torch.ones(2, 3, 12, 16, dtype=torch.float64)
    feats[1] *= 3.0
    grid = VoxelGrid((-2.0, -0.5, 0.5), 0.1, (40, 10, 10))
    vol, count = net.volume(feats, K, T, grid)
    one = torch.tensor(1.0, dtype=torch.float64)
    both = count == 2
    first = (count == 1) & torch.isclose(vol[0], one)
    second = (count == 1) & torch.isclose(vol[0], 3 * one)
    assert both.any() and first.any() and second.any()
    assert torch.allclose(vol[:, both], torch.full_like(vol[:, both], 2.0))  # (1 + 3) / 2
    assert torch.all(vol[:, count == 0] == 0)
    assert torch.all(first | second | both | (count == 0))


def test_atlas_trains_with_the_tsdf_loss_only_and_reaches_its_features():
    from bench.training.atlas_task import AtlasTask
    from bench.training.volume_data import VolumeDataset
    from bench.synthetic import make_scene
    from torch.utils.data import default_collate

    cfg = load_config(VolumeFusionConfig, "volumefusion/cpu.yaml", TINY + ["stage2.train_volume=[16,16,16]", "stage2.views_per_volume=3"])
    scene = make_scene(seed=0, n_frames=6, hw=(48, 64))
    batch = default_collate([VolumeDataset([scene], cfg, samples_per_scene=1)[0]])
    task = AtlasTask()
    model = task.build_model(cfg)
    loss, parts = task.compute_loss(model, batch, cfg)
    assert set(parts) == {"loss_tsdf"}
    assert loss.item() == pytest.approx(cfg.stage2.gamma_tsdf * parts["loss_tsdf"])
    loss.backward()
    g = model.features.out.weight.grad
    assert g is not None and g.abs().sum() > 0


def test_atlas_method_reconstructs_a_scene_from_a_checkpoint(tmp_path):
    from bench.synthetic import make_scene
    from methods.base import load_method
    from methods.checkpoint import save_checkpoint

    cfg = load_config(VolumeFusionConfig, "volumefusion/cpu.yaml", TINY)
    torch.manual_seed(0)
    path = save_checkpoint(tmp_path / "atlas.pt", task="atlas", config=asdict(cfg), model=AtlasNet(cfg).state_dict())
    scene = make_scene(seed=3, n_frames=4, hw=(48, 64))
    rec = load_method("atlas", checkpoint=str(path)).reconstruct(scene)
    assert rec.tsdf is not None and not rec.depths and rec.depth_from == "mesh"
    assert np.all(np.abs(rec.tsdf.tsdf) <= 1)
    with pytest.raises(ValueError, match="variants"):
        load_method("atlas:big", checkpoint=str(path))
